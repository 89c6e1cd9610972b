"""Every way a user's file is rejected before training: exit code 2, one paragraph naming the column and the first
offending rows, and nothing written (no outputs directory, no MLflow store)."""

import numpy as np
import pytest

from rlformulate.cli import main
from tests.own_logs import sessions_frame, write_config


def _set(frame, col, rows, value):
    frame = frame.copy()
    frame[col] = frame[col].astype(object)
    for r in rows:
        frame.loc[r, col] = value
    return frame


def _dup_header(frame):
    frame = frame.copy()
    frame.columns = ["hr" if c == "hrv" else c for c in frame.columns]
    return frame


def _unsorted(frame):
    frame = frame.copy()
    frame.loc[[2, 3], "t"] = [4, 3]  # session s0: t = 1, 2, 4, 3, ...
    return frame


CASES = {
    "missing column": (lambda f: f.drop(columns=["tank_a"]), {},
                       "column(s) 'tank_a' (schema.features.task) named by dataset.schema are not in the file"),
    "explicit optional role missing": (lambda f: f.drop(columns=["p_action"]), {},
                                       "'p_action' (schema.propensity) named by dataset.schema are not in the file"),
    "duplicated column": (_dup_header, {}, "column(s) ['hr'] appear more than once in the header"),
    "non-numeric feature": (lambda f: _set(f, "hr", [3, 9], "high"), {},
                            "column 'hr': 2 value(s) are not finite numbers (empty, text, NaN or inf), first at rows "
                            "3, 9 (CSV lines 5, 11): ['high', 'high']. Fix them, or set dataset.on_invalid: drop_episodes"),
    "non-finite reward": (lambda f: _set(f, "task_error", [12], np.inf), {},
                          "column 'task_error': 1 value(s) are not finite numbers (empty, text, NaN or inf), first at "
                          "row 12 (CSV line 14)"),
    "unsorted steps": (_unsorted, {}, "column 't': steps must be strictly increasing within an episode (rows "
                                      "unsorted, or a step logged twice); 1 offending row(s), first at row 3 (CSV line "
                                      "5): episode 's0' has 3 after 4 at row 2 (CSV line 4)."),
    "duplicate steps": (lambda f: _set(f, "t", [10], 2), {},
                        "column 't': steps must be strictly increasing within an episode (rows unsorted, or a step "
                        "logged twice); 1 offending row(s), first at row 10 (CSV line 12): episode 's1' has 2 after 2"),
    "every episode one step, none terminal": (
        lambda f: f.assign(session_id=[f"e{i}" for i in range(len(f))], done=False), {},
        "every episode (48) is a single step that does not end in a terminal, so none has a transition (the next "
        "observation of a timeout is unknown), e.g. episode 'e0' at rows 0, 1, 2, 3, 4 and 43 more (CSV lines 2, 3, "
        "4, 5, 6)"),
    "single action": (lambda f: f.assign(automation="auto"), {},
                      "column 'automation': every row has the same action 'auto'; with a single action there is no "
                      "decision to learn"),
    "too many labels": (lambda f: f.assign(automation=[f"mode{i}" for i in range(len(f))]), {"max_actions": 20},
                        "column 'automation': 48 distinct labels, more than dataset.max_actions = 20"),
    "terminal before the last step": (lambda f: _set(f, "done", [17], True), {},
                                      "column 'done': 1 terminal flag(s) before an episode's last step, first at row "
                                      "17 (CSV line 19)"),
    "propensity outside (0, 1]": (lambda f: _set(f, "p_action", [4, 30, 31], 0.0), {},
                                  "column 'p_action' (schema.propensity): 3 probabilit(ies) are not in (0, 1], first at "
                                  "rows 4, 30, 31 (CSV lines 6, 32, 33)"),
}


def run_rejected(tmp_path, monkeypatch, capsys, config):
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", str(config), "--output-dir", str(tmp_path / "outputs")]) == 2
    err = capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no outputs/, no mlflow.db, no study directory
    assert "Traceback" not in err and err.count("\n") == 1  # one paragraph
    return err


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_file_is_rejected_with_its_column_and_rows(tmp_path, monkeypatch, capsys, case):
    mutate, dataset, expect = CASES[case]
    config = write_config(tmp_path, mutate(sessions_frame()), **dataset)
    assert expect in run_rejected(tmp_path, monkeypatch, capsys, config)


def test_an_empty_file_and_an_unreadable_one(tmp_path, monkeypatch, capsys):
    config = write_config(tmp_path, None)
    (tmp_path / "sessions.csv").write_text("")
    assert "sessions.csv: the file is empty" in run_rejected(tmp_path, monkeypatch, capsys, config)
    (tmp_path / "sessions.csv").write_text(",".join(sessions_frame().columns) + "\n")
    assert "sessions.csv: the file has a header but no rows" in run_rejected(tmp_path, monkeypatch, capsys, config)
    config = write_config(tmp_path, None, name="sessions.parquet")
    (tmp_path / "sessions.parquet").write_bytes(b"not a parquet file at all")
    assert "sessions.parquet: cannot be read as parquet" in run_rejected(tmp_path, monkeypatch, capsys, config)


@pytest.mark.parametrize("value, expect", [
    (np.inf, "column 'automation': 1 numeric action(s) are not integers >= 0, first at row 3 (CSV line 5): [inf]"),
    (-np.inf, "column 'automation': 1 numeric action(s) are not integers >= 0, first at row 3 (CSV line 5): [-inf]"),
    (1e20, "column 'automation': actions up to 100000000000000000000, more than dataset.max_actions = 50"),
])
def test_an_infinite_or_huge_integer_action_is_rejected_naming_the_column(tmp_path, monkeypatch, capsys, value, expect):
    """Found by `make fuzz`: inf passed the integer check (inf == round(inf)) and became an int64 garbage value,
    and the inferred action size of 1 then failed the schema model with a traceback."""
    frame = sessions_frame().assign(automation=lambda f: [i % 3 for i in range(len(f))]).astype({"automation": float})
    frame.loc[3, "automation"] = value
    assert expect in run_rejected(tmp_path, monkeypatch, capsys, write_config(tmp_path, frame))
