"""Issue 36, item 4: a user's file at its edges.

- A one-step episode that ends in a terminal is one transition, and d3rlpy trains on it: it is kept.
- A one-step episode that ends in a timeout has no transition (d3rlpy's ``MDPDataset`` drops it):
  it is dropped, and counted in a warning, so the table holds the same episodes as d3rlpy's buffer.
  A file of nothing else is refused (``test_user_file_rejected``: exit code 2, nothing written).
- A feature with zero variance, a feature group that is empty (no columns, or only constant ones)
  and an action that appears only once are named in a warning; the file is still read.
"""

import logging
import subprocess
import sys

import numpy as np
import pandas as pd

from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import to_mdp_dataset
from rlformulate.data.user_files import read_user_file
from tests.flows.test_own_logs_example import ROOT
from tests.own_logs import SCHEMA, sessions_frame, write_config

FEATURES = [c for cols in SCHEMA["features"].values() for c in cols]


def _with_episode(frame, name, done, at=None):
    """``frame`` with a one-step episode ``name`` (a copy of row 0) inserted before row ``at`` (default: appended)."""
    solo = frame.iloc[[0]].assign(session_id=name, t=1, done=done)
    at = len(frame) if at is None else at
    return pd.concat([frame.iloc[:at], solo, frame.iloc[at:]], ignore_index=True)


def _read(tmp_path, frame, name="s.csv", **schema):
    path = tmp_path / name
    frame.to_csv(path, index=False)
    return read_user_file(path, TableSchemaConfig.model_validate({**SCHEMA, **schema}))


def _mdp(table):
    obs = table.frame[table.feature_names].to_numpy(np.float32)
    rewards = table.frame[[table.component_column(c) for c in table.schema.reward_components]].sum(axis=1)
    return to_mdp_dataset(obs, table, rewards.to_numpy(np.float32))


def test_a_one_step_episode_that_ends_in_a_terminal_is_kept_and_d3rlpy_trains_on_it(tmp_path):
    import d3rlpy

    frame = _with_episode(sessions_frame(n_sessions=4, n_steps=4), "solo", done=True)
    table = _read(tmp_path, frame)
    assert table.n_episodes == 5 and table.n_transitions == 17
    solo = table.frame[table.frame["session_id"] == "solo"]
    assert solo["t"].tolist() == [0] and solo["done"].tolist() == [True] and solo["truncated"].tolist() == [False]
    mdp = _mdp(table)
    # s0, s2 end done (4 transitions each), s1, s3 are cut (timeouts: 3 each), solo is 1 terminal transition
    assert [(e.size(), e.terminated, e.transition_count) for e in mdp.episodes] == [
        (4, True, 4), (4, False, 3), (4, True, 4), (4, False, 3), (1, True, 1)]
    quiet = d3rlpy.logging.NoopAdapterFactory()
    cql = d3rlpy.algos.DiscreteCQLConfig(batch_size=8).create(device="cpu:0")
    cql.fit(mdp, n_steps=5, n_steps_per_epoch=5, show_progress=False, logger_adapter=quiet)
    fqe = d3rlpy.ope.DiscreteFQE(algo=cql, config=d3rlpy.ope.FQEConfig(batch_size=8))
    fqe.fit(mdp, n_steps=5, n_steps_per_epoch=5, show_progress=False, logger_adapter=quiet)
    x = table.frame[FEATURES].to_numpy(np.float32)
    assert np.isfinite(fqe.predict_value(x, cql.predict(x))).all()
    row = sessions_frame(n_sessions=1, n_steps=1).iloc[0].to_dict()
    steps = [{**row, "session_id": f"e{i}", "done": True, "automation": ["auto", "off"][i % 2]} for i in range(4)]
    only = _read(tmp_path, pd.DataFrame(steps), name="only.csv")
    assert only.n_episodes == 4 and _mdp(only).transition_count == 4  # a file of one-step terminal episodes
    cql.fit(_mdp(only), n_steps=3, n_steps_per_epoch=3, show_progress=False, logger_adapter=quiet)


def test_a_one_step_episode_that_ends_in_a_timeout_is_dropped_and_counted_as_d3rlpy_drops_it(tmp_path, caplog):
    base = sessions_frame(n_sessions=4, n_steps=4)
    frame = _with_episode(base, "lone", done=False, at=8)  # between s1 and s2: CSV line 10
    with caplog.at_level(logging.WARNING, logger="rlformulate"):
        table = _read(tmp_path, frame)
    assert ("s.csv: dropped 1 one-step episode(s) that end in a timeout, not a terminal (no transition: the next "
            "observation is unknown; d3rlpy drops them too): ['lone'] at row 8 (CSV line 10)") in caplog.text
    without = _read(tmp_path, base, name="without.csv")
    assert "lone" not in set(table.frame["session_id"]) and table.n_episodes == 4
    assert table.fingerprint == without.fingerprint  # exactly the file without that episode
    # d3rlpy, given the raw steps (lone included), keeps the same episodes and transitions as our table
    last = np.r_[frame["session_id"].to_numpy()[1:] != frame["session_id"].to_numpy()[:-1], True]
    from d3rlpy.dataset import MDPDataset

    raw = MDPDataset(frame[FEATURES].to_numpy(np.float32), np.zeros((len(frame), 1), np.int64),
                     np.zeros((len(frame), 1), np.float32), (last & frame["done"]).to_numpy(np.float32),
                     (last & ~frame["done"]).to_numpy(np.float32), action_size=3)
    ours = _mdp(table)
    assert len(raw.episodes) == len(ours.episodes) == 4 and raw.transition_count == ours.transition_count == 14


def test_zero_variance_empty_groups_and_a_lone_action_are_named_in_warnings(tmp_path, caplog):
    frame = sessions_frame(n_sessions=4, n_steps=6)
    frame["hr"], frame["hrv"], frame["tank_a"] = 70.0, 50.0, 2.5  # physio is all constant; tank_a too
    frame.loc[frame["automation"] == "off", "automation"] = "auto"
    frame.loc[7, "automation"] = "off"  # once
    features = {**SCHEMA["features"], "voice": []}
    with caplog.at_level(logging.WARNING, logger="rlformulate"):
        table = _read(tmp_path, frame, features=features)
    text = caplog.text
    assert table.n_transitions == 24  # warned about, not refused
    for col, group, value in (("tank_a", "task", "2.5"), ("hr", "physio", "70"), ("hrv", "physio", "50")):
        assert (f"feature {col!r} (schema.features.{group}) has zero variance: it is {value} in every row, so it "
                f"tells no state from another") in text
    assert "'tracking_err'" not in text and "'gauges_out'" not in text
    assert ("feature group 'voice' (schema.features.voice) is empty: it has no columns, so a candidate state space "
            "that includes it gains nothing") in text
    assert ("feature group 'physio' (schema.features.physio) is empty of information: every one of its columns "
            "['hr', 'hrv'] has zero variance") in text
    assert "feature group 'task'" not in text
    assert ("column 'automation': action 'off' appears only once, at row 7 (CSV line 9), so there is a single "
            "example of it to learn from") in text
    assert "action 'auto'" not in text and "action 'manual'" not in text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="rlformulate"):
        _read(tmp_path, sessions_frame(n_sessions=4, n_steps=6), name="fine.csv")
    assert caplog.text == ""  # a table with none of these has no warning


def test_an_integer_action_seen_once_is_named_by_its_index(tmp_path, caplog):
    frame = sessions_frame(n_sessions=3, n_steps=4)
    frame["automation"] = [0, 1] * 6
    frame.loc[5, "automation"] = 2
    with caplog.at_level(logging.WARNING, logger="rlformulate"):
        _read(tmp_path, frame)
    assert "column 'automation': action 2 appears only once, at row 5 (CSV line 7)" in caplog.text


def test_validate_prints_the_warnings_and_exits_0(tmp_path):
    frame = sessions_frame()
    frame["hrv"] = 3.0
    config = write_config(tmp_path, _with_episode(frame, "lone", done=False))
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "validate", str(config)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "feature 'hrv' (schema.features.physio) has zero variance: it is 3 in every row" in proc.stderr
    assert "dropped 1 one-step episode(s) that end in a timeout" in proc.stderr
    assert "dataset 48 rows, 6 episodes" in proc.stdout
    assert "Traceback" not in proc.stderr
