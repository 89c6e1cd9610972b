"""Issue 18, item 8: property-based tests of the dataset validator (hypothesis).

A logged table with random NaNs, infinities, strings, wrong dtypes, missing columns, unsorted or
duplicated steps and mixed-type episode ids is either rejected with a ``DatasetError`` (exit
code 2) that names the column or the row, or accepted; an accepted table satisfies, by an
independent check, everything the studies rely on. Two validators are fuzzed: the canonical
table's (``data.validate_frame``: collected tables, exported files) and a user's own file
(``user_files.read_user_file``: CSV or Parquet in the user's own layout).
"""

from __future__ import annotations

import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import DatasetError, fingerprint_frame, validate_frame
from rlformulate.data.user_files import read_user_file

FUZZ = settings()  # the loaded profile (tests/conftest.py): "ci", fixed, or "fuzz", random
FEATURES, COMPONENTS, ACTIONS = ["f0", "f1"], ["c0"], 3
SCHEMA = TableSchemaConfig(features={"g": FEATURES}, reward_components=COMPONENTS, action_size=ACTIONS)
NUMERIC = FEATURES + ["r.c0"]
COLUMNS = ["episode", "step", "action", "terminal", "truncated", "behavior_prob", *NUMERIC]

odd_values = st.sampled_from([np.nan, np.inf, -np.inf, None, "x", "", "nan", "1e999", True, -1, 0.5, 3, 10**20, 10**400,
                              "False", "0", 1.0])


@st.composite
def valid_frames(draw) -> pd.DataFrame:
    """A canonical table: episodes of 2-5 steps, the last terminal or truncated."""
    lengths = draw(st.lists(st.integers(2, 5), min_size=1, max_size=4))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    rows = []
    for e, n in enumerate(lengths):
        ends = draw(st.sampled_from(["terminal", "truncated"]))
        for t in range(n):
            rows.append({"episode": e, "step": t, "action": int(rng.integers(ACTIONS)),
                         "terminal": t == n - 1 and ends == "terminal", "truncated": t == n - 1 and ends == "truncated",
                         "behavior_prob": float(rng.uniform(0.05, 1.0)),
                         **{c: float(rng.normal()) for c in NUMERIC}})
    return pd.DataFrame(rows, columns=COLUMNS)


def _cast(frame: pd.DataFrame, col: str, kind: str) -> tuple[pd.DataFrame, str]:
    """``frame`` with ``col`` cast to ``kind``; a cast pandas refuses ('ep0' to float) leaves the column as it was,
    since no table can have that column (found by ``make fuzz``: the generator itself raised)."""
    try:
        return frame.assign(**{col: frame[col].astype(kind)}), "dtype"
    except (ValueError, TypeError):
        return frame, f"dtype {kind} refused"


@st.composite
def mutations(draw, frame: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Up to three damages of ``frame``; returns the damaged copy and what was done (for the report)."""
    frame, done = frame.copy(), []
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["cell", "cell", "dtype", "drop", "shuffle", "swap", "duplicate", "episode_type",
                                   "step_offset"]))
        col = draw(st.sampled_from(list(frame.columns))) if len(frame.columns) else None
        row = draw(st.integers(0, max(0, len(frame) - 1)))
        if op == "cell" and col is not None and len(frame):
            frame[col] = frame[col].astype(object)
            frame.iloc[row, frame.columns.get_loc(col)] = draw(odd_values)
        elif op == "dtype" and col is not None:
            kind = draw(st.sampled_from(["str", "float", "object", "category", "bool"]))
            frame, op = _cast(frame, col, kind)
        elif op == "drop" and col is not None:
            frame = frame.drop(columns=[col])
        elif op == "shuffle":
            frame = frame.sample(frac=1.0, random_state=draw(st.integers(0, 1000))).reset_index(drop=True)
        elif op == "swap" and len(frame) > 1:
            other = draw(st.integers(0, len(frame) - 1))
            order = list(range(len(frame)))
            order[row], order[other] = order[other], order[row]
            frame = frame.iloc[order].reset_index(drop=True)
        elif op == "duplicate" and len(frame):
            frame = pd.concat([frame.iloc[: row + 1], frame.iloc[row:]]).reset_index(drop=True)
        elif op == "episode_type" and "episode" in frame.columns and len(frame):
            frame["episode"] = frame["episode"].astype(object)
            frame.loc[frame["episode"] == frame["episode"].iloc[row], "episode"] = f"ep{row}"
        elif op == "step_offset" and "step" in frame.columns and len(frame):
            frame["step"] = frame["step"].astype(object)
            frame.iloc[row, frame.columns.get_loc("step")] = draw(st.sampled_from([-1, 1.5, 99, "2", None]))
        done.append(f"{op}:{col}:{row}")
    return frame, done


def _names_column_or_row(message: str, columns) -> bool:
    quoted = {m for m in re.findall(r"'([^']*)'", message)}
    return bool(quoted & {str(c) for c in columns} | quoted & set(COLUMNS)) or bool(re.search(r"\brows? \d", message)) \
        or "missing column" in message or "no rows" in message


def _number(v) -> bool:
    """A finite number, not a flag. A Python int beyond int64 (10**20) is one too: ``np.isfinite`` cannot take it
    (found by ``make fuzz``), so the check goes through float."""
    if not isinstance(v, int | float | np.integer | np.floating) or isinstance(v, bool | np.bool_):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:  # an int too large for a float
        return False


def test_an_int_too_large_for_a_float_is_rejected_naming_column_and_row():
    frame = pd.DataFrame([{"episode": 0, "step": t, "action": t % 3, "terminal": t == 2, "truncated": False,
                           "behavior_prob": 0.5, "f0": 0.1, "f1": 0.2, "r.c0": 1.0} for t in range(3)], columns=COLUMNS)
    frame["f1"] = frame["f1"].astype(object)
    frame.loc[1, "f1"] = 10**400  # pd.to_numeric raised OverflowError: a traceback
    with pytest.raises(DatasetError, match=r"column 'f1', row 1: value is not a finite number"):
        validate_frame(frame, SCHEMA, "t")
    frame.loc[1, "f1"] = 10**20  # beyond int64, but a finite float
    validate_frame(frame, SCHEMA, "t")


def test_the_independent_check_takes_ints_beyond_int64():
    assert _number(10**20) and _number(np.int64(3)) and _number(-0.5)
    assert not _number(10**400) and not _number(np.inf) and not _number(True) and not _number("1")


def canonical_ok(frame: pd.DataFrame, s: TableSchemaConfig) -> list[str]:
    """An independent check, value by value, of what the studies rely on; the problems found (none for a good table)."""
    problems = []
    for col in [c for cols in s.features.values() for c in cols] + [s.component_prefix + c for c in s.reward_components]:
        if not all(map(_number, frame[col])):
            problems.append(f"{col}: not finite numbers")
    if not all(_number(x) and x == int(x) and 0 <= x < s.action_size for x in frame[s.action]):
        problems.append("action: not integers in range")
    for col in (s.terminal, s.truncated):
        if not all(isinstance(v, bool | np.bool_) or (_number(v) and v in (0, 1)) for v in frame[col]):
            problems.append(f"{col}: not true/false")
    ep = frame[s.episode].tolist()
    runs = [e for i, e in enumerate(ep) if i == 0 or e != ep[i - 1]]
    if len(set(map(repr, runs))) != len(runs) or any(e is None or e != e for e in ep):
        problems.append("episode: an id missing or in two runs")
    step, t = frame[s.step].tolist(), 0
    for i, e in enumerate(ep):
        t = 0 if i == 0 or e != ep[i - 1] else t + 1
        if not (_number(step[i]) and step[i] == t):
            problems.append(f"step: row {i} is not {t}")
            break
    if s.propensity and not all(_number(p) and 0 < p <= 1 for p in frame[s.propensity]):
        problems.append("propensity outside (0, 1]")
    return problems


@FUZZ
@given(st.data())
def test_a_damaged_canonical_table_is_rejected_naming_column_or_row_or_is_truly_valid(data):
    frame, done = data.draw(valid_frames().flatmap(mutations))
    try:
        validate_frame(frame, SCHEMA, "t.parquet")
    except DatasetError as exc:
        assert _names_column_or_row(str(exc), frame.columns), (str(exc), done)
        event("rejected")
        return
    event("accepted" + (" (damaged)" if done else ""))
    assert canonical_ok(frame, SCHEMA) == [], (done, frame)
    assert fingerprint_frame(frame, SCHEMA).startswith("sha256:")


def _parquet_storable(frame: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """``frame`` as a Parquet file can hold it: a column of mixed types (pyarrow stores one type per column) is
    written as text, as a spreadsheet or a script exporting it would; returns the frame and those columns."""
    import pyarrow as pa

    frame, as_text = frame.copy(), []
    for col in frame.columns:
        try:
            pa.array(frame[col], from_pandas=True)
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
            frame[col] = frame[col].map(lambda v: None if v is None else str(v))  # None stays a null (NaN)
            as_text.append(str(col))
    return frame, as_text


def test_a_mixed_type_column_is_stored_as_text_in_parquet():
    frame = pd.DataFrame({"a": [1.0, "x", None], "b": [1, 2, 3]})
    stored, as_text = _parquet_storable(frame)
    assert as_text == ["a"] and stored["a"].tolist()[:2] == ["1.0", "x"] and pd.isna(stored["a"][2])
    assert stored["b"].tolist() == [1, 2, 3]
    stored.to_parquet(Path(tempfile.mkdtemp()) / "t.parquet")


@FUZZ
@given(st.data(), st.sampled_from([".csv", ".parquet"]))
def test_a_damaged_user_file_is_rejected_naming_column_or_row_or_is_read(data, suffix):
    frame, done = data.draw(valid_frames().flatmap(mutations))
    schema = TableSchemaConfig(features={"g": FEATURES}, reward_components=COMPONENTS)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"log{suffix}"
        if suffix == ".csv":
            frame.to_csv(path, index=False)
        else:
            frame, stored_as_text = _parquet_storable(frame)
            done += [f"stored as text:{c}" for c in stored_as_text]
            frame.to_parquet(path, index=False)
        try:
            table = read_user_file(path, schema)
        except DatasetError as exc:
            assert _names_column_or_row(str(exc), frame.columns) or "file" in str(exc), (str(exc), done)
            assert [p.name for p in Path(tmp).iterdir()] == [path.name], done  # a rejected read writes nothing
            event(f"rejected {suffix}")
            return
    event(f"read {suffix}" + (" (damaged)" if done else ""))
    assert canonical_ok(table.frame, table.schema) == [], done
    assert table.n_transitions <= len(frame) and table.fingerprint.startswith("sha256:")


def test_the_valid_tables_themselves_are_accepted():
    """The generator's undamaged tables are valid: the properties above are not vacuous."""
    frame = pd.DataFrame([{"episode": e, "step": t, "action": t % 3, "terminal": t == 2, "truncated": False,
                           "behavior_prob": 0.5, "f0": 0.1, "f1": 0.2, "r.c0": 1.0}
                          for e in range(2) for t in range(3)], columns=COLUMNS)
    validate_frame(frame, SCHEMA, "t")
    assert canonical_ok(frame, SCHEMA) == []


@pytest.mark.parametrize("column, value", [("terminal", "False"), ("terminal", np.nan), ("truncated", 0.5),
                                           ("terminal", "yes")])
def test_a_flag_that_is_not_true_or_false_is_rejected_naming_column_and_row(column, value):
    frame = pd.DataFrame([{"episode": 0, "step": t, "action": t % 3, "terminal": False, "truncated": t == 2,
                           "behavior_prob": 0.5, "f0": 0.1, "f1": 0.2, "r.c0": 1.0} for t in range(3)], columns=COLUMNS)
    frame[column] = frame[column].astype(object)
    frame.loc[2, column] = value  # astype(bool) made "False", NaN and 0.5 all True: accepted as ending the episode
    with pytest.raises(DatasetError, match=rf"column '{column}', row 2"):
        validate_frame(frame, SCHEMA, "t")


def test_a_cast_pandas_refuses_leaves_the_column_and_is_recorded():
    frame = pd.DataFrame({"episode": ["ep0", 1], "f0": [0.5, 1.0]})
    same, note = _cast(frame, "episode", "float")
    assert note == "dtype float refused" and same["episode"].tolist() == ["ep0", 1]
    cast, note = _cast(frame, "f0", "str")
    assert note == "dtype" and cast["f0"].tolist() == ["0.5", "1.0"]
