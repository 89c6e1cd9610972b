"""Your own logged file (``dataset.source: file``): its column roles, read into the canonical logged table.

A user's CSV or Parquet file is laid out as their system logged it: any episode id, a step
column or any sortable ``order_by`` column, actions as integers or labels, reward components
named as they are, and optional roles (terminal, truncated, propensity, behaviour policy) that
may be absent. :func:`read_user_file` checks it strictly — each problem is one paragraph naming
the column and the first offending rows — and returns the canonical table every study reads:
episodes contiguous, steps ``0..n-1``, integer actions ``0..K-1`` (labels mapped in sorted order,
the mapping kept in the resolved schema and so in the fingerprint), boolean terminal and
truncated flags. Nothing in a config is evaluated as code.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import (
    DatasetError,
    LoggedDataset,
    fingerprint_frame,
    validate_frame,
)
from rlformulate.data.weak_spots import weak_spots

log = logging.getLogger(__name__)

SHOWN = 5  # offending rows named in a message
TRUE, FALSE = {"true", "t", "yes", "y", "1", "1.0"}, {"false", "f", "no", "n", "0", "0.0"}


def read_user_file(path: str | Path, schema: TableSchemaConfig, *, on_invalid: str = "fail",
                   max_actions: int = 50) -> LoggedDataset:
    """Read, check and normalise a user's logged file. Raises DatasetError naming the column and rows."""
    path = Path(path)
    where = str(path)
    frame = _read(path)
    rows = _Rows(path.suffix.lower() == ".csv")
    roles = _columns_of(frame, schema, where)
    numeric = [c for cols in schema.features.values() for c in cols]
    numeric += [schema.component_prefix + c for c in schema.reward_components]
    frame = _numeric_values(frame, numeric, on_invalid, where, rows, roles[schema.episode])
    frame = _ordered(frame, schema, roles, where, rows)
    episode = frame[schema.episode].to_numpy()
    first = np.r_[True, episode[1:] != episode[:-1]]
    last = np.r_[first[1:], True]
    terminal = _flags(frame, roles.get("terminal"), where, rows)
    truncated = _flags(frame, roles.get("truncated"), where, rows)
    frame, first, last, terminal, truncated = _without_lone_timeouts(frame, first, last, terminal, truncated, schema,
                                                                     where, rows)
    for name, flag in (("terminal", terminal), ("truncated", truncated)):
        early = flag & ~last
        if early.any():
            raise DatasetError(f"{where}: column {roles[name]!r}: {int(early.sum())} {name} flag(s) before an "
                               f"episode's last step, first at {rows.name(frame.index[early])}; an episode ends at "
                               f"its last row (check schema.episode and the row order).")
    both = terminal & truncated
    if both.any():
        raise DatasetError(f"{where}: columns {roles['terminal']!r} and {roles['truncated']!r} are both true at "
                           f"{rows.name(frame.index[both])}; a step ends its episode one way.")
    truncated = truncated | (last & ~terminal)  # a log that ends without a terminal was cut: a timeout
    actions, labels, action_size = _actions(frame[schema.action], schema, max_actions, where, rows)
    canonical = frame.reset_index(drop=True)  # every column of the file, in its order: role columns normalised
    step = schema.step if schema.order_by is None else _free("step", canonical.columns)
    starts = np.flatnonzero(first)
    _put(canonical, step, np.arange(len(frame)) - np.repeat(starts, np.diff(np.r_[starts, len(frame)])))
    _put(canonical, schema.action, actions)
    taken = set(canonical.columns) - {roles.get("terminal"), roles.get("truncated")}
    names = {"terminal": roles.get("terminal") or _free(schema.terminal, taken),
             "truncated": roles.get("truncated") or _free(schema.truncated, taken)}
    _put(canonical, names["terminal"], terminal)
    _put(canonical, names["truncated"], truncated)
    names["propensity"], names["behavior_policy"] = roles.get("propensity"), roles.get("behavior_policy")
    if names["propensity"]:
        _propensities(frame, names["propensity"], where, rows)
    resolved = TableSchemaConfig(
        features=schema.features, reward_components=schema.reward_components, component_prefix=schema.component_prefix,
        episode=schema.episode, step=step, action=schema.action, action_labels=labels, action_size=action_size,
        **names,
    )
    validate_frame(canonical, resolved, where)
    table = LoggedDataset(canonical, resolved, path, fingerprint_frame(canonical, resolved))
    for warning in weak_spots(table, frame.index, rows.name):
        _warn_once(f"{where}: {warning}")
    return table


_WARNED: set[str] = set()  # a study reads its file in the flow and in tasks: each warning once per process


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.add(message)
        log.warning("%s", message)


def _without_lone_timeouts(frame, first, last, terminal, truncated, s: TableSchemaConfig, where: str, rows: _Rows):
    """Drop the one-step episodes that do not end in a terminal, and say how many (a warning).

    Such an episode has no transition: its one step ends in a timeout, so its next observation is
    unknown, and d3rlpy's ``MDPDataset`` drops it (``transition_count`` 0; the episode is not stored).
    Dropping it here keeps the table and d3rlpy's buffer the same episodes. A one-step episode that
    ends in a terminal is one transition (next observation zero, terminal 1) and is kept.
    Raises DatasetError when nothing would be left.
    """
    lone = first & last & ~terminal
    if not lone.any():
        return frame, first, last, terminal, truncated
    ids = [_plain(e) for e in frame[s.episode].to_numpy()[lone][:SHOWN]]
    if lone.all():
        raise DatasetError(f"{where}: every episode ({int(lone.sum())}) is a single step that does not end in a "
                           f"terminal, so none has a transition (the next observation of a timeout is unknown), e.g. "
                           f"episode {ids[0]!r} at {rows.name(frame.index[lone])}; check schema.episode "
                           f"({s.episode!r}) and schema.terminal ({s.terminal!r}).")
    _warn_once(f"{where}: dropped {int(lone.sum())} one-step episode(s) that end in a timeout, not a terminal (no "
               f"transition: the next observation is unknown; d3rlpy drops them too): {ids} at "
               f"{rows.name(frame.index[lone])}")
    keep = ~lone
    return frame[keep], first[keep], last[keep], terminal[keep], truncated[keep]


class _Rows:
    """Names rows as 0-based data rows, with the CSV's line numbers (the header is line 1)."""

    def __init__(self, csv: bool):
        self.csv = csv

    def name(self, index) -> str:
        shown = [int(i) for i in list(index)[:SHOWN]]
        more = f" and {len(index) - SHOWN} more" if len(index) > SHOWN else ""
        text = ("row " if len(shown) == 1 else "rows ") + ", ".join(map(str, shown)) + more
        if self.csv:
            text += " (CSV line" + ("s " if len(shown) > 1 else " ") + ", ".join(str(i + 2) for i in shown) + ")"
        return text


def _read(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise DatasetError(f"dataset.path: {path} does not exist")
    if path.stat().st_size == 0:
        raise DatasetError(f"{path}: the file is empty; it needs a header and one row per logged step")
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet", ".pq"):
        raise DatasetError(f"dataset.path: {path} must end in .csv or .parquet (read with pandas / pyarrow)")
    try:
        if suffix == ".csv":
            header = pd.read_csv(path, header=None, nrows=1).iloc[0].astype(str).tolist()
            frame = pd.read_csv(path)
        else:
            frame = pd.read_parquet(path)
            header = list(map(str, frame.columns))
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file for the user
        raise DatasetError(f"{path}: cannot be read as {suffix.lstrip('.')}: {type(exc).__name__}: {exc}") from None
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise DatasetError(f"{path}: column(s) {dup} appear more than once in the header; each column needs its "
                           f"own name")
    if len(frame) == 0:
        raise DatasetError(f"{path}: the file has a header but no rows")
    return frame


def _columns_of(frame: pd.DataFrame, s: TableSchemaConfig, where: str) -> dict[str, str]:
    """Check that every role the config names is a column; returns role -> column (optional roles if present)."""
    needed = [("episode", s.episode), ("order_by" if s.order_by else "step", s.order_by or s.step),
              ("action", s.action)]
    needed += [(f"features.{g}", c) for g, cols in s.features.items() for c in cols]
    needed += [("reward_components", s.component_prefix + c) for c in s.reward_components]
    taken = {c for _, c in needed}
    roles = {s.episode: s.episode}
    for role in ("terminal", "truncated", "propensity", "behavior_policy"):
        column = getattr(s, role)
        if column is None:
            continue
        # named explicitly, and not merely the default written out (a study's saved config, read again by
        # rerun or export, has every field set): then the column must exist
        if role in s.model_fields_set and column != type(s).model_fields[role].default:
            needed.append((role, column))
            roles[role] = column
        elif column in frame.columns and column not in taken:
            roles[role] = column
    missing = [(r, c) for r, c in needed if c not in frame.columns]
    if missing:
        named = ", ".join(f"{c!r} (schema.{r})" for r, c in missing[:8])
        cols = list(map(str, frame.columns))
        shown = cols[:30] + (["..."] if len(cols) > 30 else [])
        raise DatasetError(f"{where}: column(s) {named} named by dataset.schema are not in the file; its columns are "
                           f"{shown}. Fix the names in dataset.schema (or component_prefix).")
    return roles


def _numeric_values(frame: pd.DataFrame, columns: list[str], on_invalid: str, where: str, rows: _Rows,
                    episode: str) -> pd.DataFrame:
    bad_any = np.zeros(len(frame), dtype=bool)
    for col in columns:
        values = pd.to_numeric(frame[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any() and on_invalid == "fail":
            raise DatasetError(f"{where}: column {col!r}: {int(bad.sum())} value(s) are not finite numbers (empty, "
                               f"text, NaN or inf), first at {rows.name(frame.index[bad])}: "
                               f"{frame[col][bad].head(3).tolist()}. Fix them, or set dataset.on_invalid: "
                               f"drop_episodes to drop the episodes that have them.")
        bad_any |= bad
        if not pd.api.types.is_numeric_dtype(frame[col]) or frame[col].dtype == bool:
            frame = frame.assign(**{col: values})
    if bad_any.any():
        dropped = frame.loc[bad_any, episode].unique()
        keep = ~frame[episode].isin(dropped).to_numpy()
        if not keep.any():
            raise DatasetError(f"{where}: every episode has non-finite feature or reward values "
                               f"(dataset.on_invalid: drop_episodes dropped them all), first at "
                               f"{rows.name(frame.index[bad_any])}")
        log.warning("%s: dropped %d episode(s) with non-finite values (dataset.on_invalid: drop_episodes): %s",
                    where, len(dropped), list(dropped[:SHOWN]))
        frame = frame[keep]
    return frame


def _ordered(frame: pd.DataFrame, s: TableSchemaConfig, roles: dict, where: str, rows: _Rows) -> pd.DataFrame:
    """Rows grouped by episode (in order of first appearance), each episode in step / order_by order."""
    ep = frame[s.episode]
    if ep.isna().any():
        raise DatasetError(f"{where}: column {s.episode!r}: {int(ep.isna().sum())} row(s) have no episode id, first "
                           f"at {rows.name(frame.index[ep.isna().to_numpy()])}")
    group = ep.factorize()[0]
    key_col = s.order_by or s.step
    key = frame[key_col]
    if s.order_by is None:
        key = pd.to_numeric(key, errors="coerce")
        if key.isna().any():
            bad = key.isna().to_numpy()
            raise DatasetError(f"{where}: column {key_col!r}: {int(bad.sum())} step(s) are not numbers, first at "
                               f"{rows.name(frame.index[bad])}; or use schema.order_by for a sortable column")
    elif key.isna().any():
        bad = key.isna().to_numpy()
        raise DatasetError(f"{where}: column {key_col!r} (schema.order_by): {int(bad.sum())} empty value(s), first at "
                           f"{rows.name(frame.index[bad])}")
    tmp = pd.DataFrame({"g": group, "k": key.to_numpy()}, index=frame.index)
    try:
        order = tmp.sort_values(["g", "k"] if s.order_by else ["g"], kind="stable").index
    except TypeError as exc:
        raise DatasetError(f"{where}: column {key_col!r} (schema.order_by) cannot be sorted: {exc}") from None
    frame, tmp = frame.loc[order], tmp.loc[order]
    g, k = tmp["g"].to_numpy(), tmp["k"].to_numpy()
    same = np.r_[False, g[1:] == g[:-1]]
    previous = np.r_[k[:1], k[:-1]]
    if s.order_by is None:
        bad = same & ~(k > previous)
        what = "steps must be strictly increasing within an episode (rows unsorted, or a step logged twice)"
    else:
        bad = same & (k == previous)
        what = "an episode's rows need distinct values to be ordered (two rows have the same value)"
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DatasetError(f"{where}: column {key_col!r}: {what}; {int(bad.sum())} offending row(s), first at "
                           f"{rows.name(frame.index[bad])}: episode {_plain(frame[s.episode].iloc[i])!r} has "
                           f"{_plain(k[i])!r} after {_plain(previous[i])!r} at {rows.name(frame.index[i - 1:i])}.")
    return frame


def _flags(frame: pd.DataFrame, column: str | None, where: str, rows: _Rows) -> np.ndarray:
    if column is None:
        return np.zeros(len(frame), dtype=bool)
    values = frame[column]
    if values.dtype == bool:
        return values.to_numpy()
    text = values.astype(str).str.strip().str.lower()
    bad = ~(text.isin(TRUE) | text.isin(FALSE)).to_numpy()
    if bad.any():
        raise DatasetError(f"{where}: column {column!r}: {int(bad.sum())} value(s) are not true/false (or 1/0), first "
                           f"at {rows.name(frame.index[bad])}: {values[bad].head(3).tolist()}")
    return text.isin(TRUE).to_numpy()


def _actions(values: pd.Series, s: TableSchemaConfig, max_actions: int, where: str,
             rows: _Rows) -> tuple[np.ndarray, list[str] | None, int]:
    """Integer actions, the labels (None for integer actions) and the action size."""
    col = s.action
    if values.isna().any():
        bad = values.isna().to_numpy()
        raise DatasetError(f"{where}: column {col!r}: {int(bad.sum())} row(s) have no action, first at "
                           f"{rows.name(values.index[bad])}")
    numeric = values.dtype != bool and not pd.to_numeric(values, errors="coerce").isna().any()
    if s.action_labels is None and numeric:
        numbers = pd.to_numeric(values)
        a = numbers.to_numpy(dtype=float)
        bad = ~np.isfinite(a) | (a != np.round(a)) | (a < 0)  # inf == round(inf): found by `make fuzz`
        if bad.any():
            raise DatasetError(f"{where}: column {col!r}: {int(bad.sum())} numeric action(s) are not integers >= 0, "
                               f"first at {rows.name(values.index[bad])}: {values[bad].head(3).tolist()}; use "
                               f"integers 0..K-1 or text labels")
        inferred = int(a.max()) + 1  # from the floats: a huge action (1e20) must not wrap around in int64
        if inferred > max_actions:
            raise DatasetError(f"{where}: column {col!r}: actions up to {inferred - 1}, more than dataset.max_actions "
                               f"= {max_actions}; is it the action column? Raise dataset.max_actions if so.")
        actions, labels = a.astype(np.int64), None
        found = np.unique(actions)
    else:
        text = values.astype(str)
        found = np.array(sorted(text.unique()))
        labels = list(s.action_labels) if s.action_labels is not None else found.tolist()
        unknown = ~text.isin(labels).to_numpy()
        if unknown.any():
            raise DatasetError(f"{where}: column {col!r}: label(s) {sorted(text[unknown].unique())[:SHOWN]} are not "
                               f"in schema.action_labels {labels}, first at {rows.name(values.index[unknown])}")
        actions = text.map({label: i for i, label in enumerate(labels)}).to_numpy(dtype=np.int64)
        inferred = len(labels)
    if len(found) < 2:
        raise DatasetError(f"{where}: column {col!r}: every row has the same action {_plain(values.iloc[0])!r}; with a single "
                           f"action there is no decision to learn (check schema.action)")
    if inferred > max_actions:
        kind = f"{len(found)} distinct labels" if labels is not None else f"actions up to {inferred - 1}"
        raise DatasetError(f"{where}: column {col!r}: {kind}, more than dataset.max_actions = {max_actions}; is it "
                           f"the action column? Raise dataset.max_actions if so.")
    given = s.action_size
    if given is not None and labels is not None and given != len(labels):
        raise DatasetError(f"{where}: schema.action_size is {given}, but column {col!r} has {len(labels)} labels "
                           f"{labels[:10]}; drop action_size (it is inferred) or fix it")
    if given is not None and labels is None and given < inferred:
        bad = actions >= given
        raise DatasetError(f"{where}: schema.action_size is {given}, but column {col!r} has action(s) up to "
                           f"{inferred - 1}, first at {rows.name(values.index[bad])}; drop action_size (it is "
                           f"inferred) or fix it")
    return actions, labels, given or inferred


def _propensities(frame: pd.DataFrame, column: str, where: str, rows: _Rows) -> None:
    p = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)
    bad = ~((p > 0) & (p <= 1))
    if bad.any():
        raise DatasetError(f"{where}: column {column!r} (schema.propensity): {int(bad.sum())} probabilit(ies) are "
                           f"not in (0, 1], first at {rows.name(frame.index[bad])}: {frame[column][bad].head(3).tolist()}")


def _put(frame: pd.DataFrame, column: str, values: np.ndarray) -> None:
    """Set a normalised column, keeping the file's own column where it already holds exactly these values."""
    if column in frame.columns:
        old = frame[column].to_numpy()
        if old.dtype.kind == values.dtype.kind and np.array_equal(old, values):
            return
    frame[column] = values


def _plain(value):
    """A numpy scalar as the Python value it holds (so that messages read 3, not np.int64(3))."""
    return value.item() if isinstance(value, np.generic) else value


def _free(name: str, taken) -> str:
    """``name``, or ``name_`` ... if a column of that name exists already."""
    while name in taken:
        name += "_"
    return name
