"""What a valid logged table may still lack: warnings, not errors.

A table can pass every check and still give a study little to work with. Each function here names
the column, group or action, so the user can see it before anything trains:

- a feature with zero variance (one value in every row) tells no state from another;
- a feature group with no columns, or whose every column has zero variance, adds nothing to a
  candidate state space that includes it;
- an action that appears in one row only gives CQL and the behaviour-policy model one example of it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from rlformulate.data.table import LoggedDataset


def _row_names(index: Sequence) -> str:
    return ("row " if len(index) == 1 else "rows ") + ", ".join(map(str, index))


def weak_spots(table: LoggedDataset, source_rows: Sequence | None = None,
               name_rows: Callable[[Sequence], str] = _row_names) -> list[str]:
    """The warnings for ``table``, one sentence each (empty for a table with none).

    ``source_rows`` maps the table's rows to the rows of the file they came from (default: the
    table's own positions), and ``name_rows`` names those rows (a CSV's line numbers, say).
    """
    s, frame = table.schema, table.frame
    rows = np.asarray(range(len(frame)) if source_rows is None else list(source_rows))
    out = []
    constant = {}
    for group, columns in s.features.items():
        for col in columns:
            values = frame[col].to_numpy(dtype=float)
            if len(values) and np.all(values == values[0]):
                constant[col] = values[0]
                out.append(f"feature {col!r} (schema.features.{group}) has zero variance: it is {values[0]:g} in "
                           f"every row, so it tells no state from another")
    for group, columns in s.features.items():
        if not columns:
            out.append(f"feature group {group!r} (schema.features.{group}) is empty: it has no columns, so a "
                       f"candidate state space that includes it gains nothing")
        elif all(c in constant for c in columns):
            out.append(f"feature group {group!r} (schema.features.{group}) is empty of information: every one of its "
                       f"columns {columns} has zero variance")
    actions = frame[s.action].to_numpy()
    found, first, counts = np.unique(actions, return_index=True, return_counts=True)
    labels = s.action_labels
    for action, row in zip(found[counts == 1], first[counts == 1]):
        shown = repr(labels[int(action)]) if labels is not None else str(int(action))
        out.append(f"column {s.action!r}: action {shown} appears only once, at {name_rows(rows[[row]])}, so there "
                   f"is a single example of it to learn from")
    return out
