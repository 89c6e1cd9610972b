"""A user's own file (dataset.source: file): column roles, label mapping, inferred action size, the study's candidates."""

import numpy as np
import pytest

from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import DatasetError, load_dataset
from rlformulate.data.user_files import read_user_file
from rlformulate.studies import load_config, validate
from tests.conftest import make_frame
from tests.own_logs import LABELS, SCHEMA, sessions_frame, write_config


def read(tmp_path, frame, name="s.csv", **schema):
    path = tmp_path / name
    frame.to_parquet(path) if name.endswith(".parquet") else frame.to_csv(path, index=False)
    return read_user_file(path, TableSchemaConfig.model_validate({**SCHEMA, **schema}))


@pytest.mark.parametrize("name", ["s.csv", "s.parquet"])
def test_labels_map_to_sorted_indices_and_steps_start_at_zero(tmp_path, name):
    frame = sessions_frame(n_sessions=3, n_steps=4)
    data = read(tmp_path, frame, name)
    s = data.schema
    assert s.action_labels == LABELS and s.action_size == 3  # inferred from the labels
    assert data.summary()["action_labels"] == {"auto": 0, "manual": 1, "off": 2}
    assert data.frame[s.action].tolist() == [LABELS.index(a) for a in frame["automation"]]
    assert data.frame["t"].tolist() == [0, 1, 2, 3] * 3  # the file's 1-based t, renumbered
    assert data.initial_rows().tolist() == [0, 4, 8]
    # no truncated column in the file: a session that ends without `done` was cut (a timeout)
    assert data.frame[s.truncated].tolist() == [False, False, False, False, False, False, False, True] + [False] * 4
    assert data.frame["done"].tolist() == [False] * 3 + [True] + [False] * 7 + [True]
    assert s.behavior_policy is None  # absent and not named: not an error
    assert data.frame["note"].tolist() == ["ok"] * 12  # other columns are kept


def test_the_mapping_is_part_of_the_fingerprint(tmp_path):
    frame = sessions_frame(n_sessions=3, n_steps=4)
    sorted_labels = read(tmp_path, frame)
    declared = read(tmp_path, frame, action_labels=["off", "manual", "auto"])
    assert declared.schema.action_labels == ["off", "manual", "auto"]
    assert declared.frame["automation"].tolist() == [2 - a for a in sorted_labels.frame["automation"]]
    assert declared.fingerprint != sorted_labels.fingerprint


def test_order_by_sorts_each_episode_and_interleaved_sessions_are_grouped(tmp_path):
    frame = sessions_frame(n_sessions=3, n_steps=4)
    frame["stamp"] = [f"2026-01-0{t}T10:00" for t in frame["t"]]
    shuffled = frame.drop(columns=["t"]).sample(frac=1.0, random_state=3)
    schema = {k: v for k, v in SCHEMA.items() if k != "step"}
    path = tmp_path / "s.csv"
    shuffled.to_csv(path, index=False)
    data = read_user_file(path, TableSchemaConfig.model_validate({**schema, "order_by": "stamp"}))
    assert data.schema.step == "step" and data.frame["step"].tolist() == [0, 1, 2, 3] * 3
    ordered = frame.sort_values(["session_id", "t"])
    assert sorted(data.frame["session_id"].unique()) == ["s0", "s1", "s2"]
    for sid, rows in data.frame.groupby("session_id", sort=False):
        expect = ordered[ordered["session_id"] == sid]
        np.testing.assert_allclose(rows["hr"].to_numpy(), expect["hr"].to_numpy())


def test_integer_actions_infer_the_size_and_a_given_size_must_agree(tmp_path):
    frame = sessions_frame(n_sessions=3, n_steps=4).assign(automation=[0, 1, 2, 1] * 3)
    assert read(tmp_path, frame).schema.action_size == 3
    assert read(tmp_path, frame).schema.action_labels is None
    assert read(tmp_path, frame, action_size=5).schema.action_size == 5  # actions 3 and 4 simply never logged
    with pytest.raises(DatasetError, match=r"schema.action_size is 2, but column 'automation' has action\(s\) up to "
                                           r"2, first at rows 2, 6, 10"):
        read(tmp_path, frame, action_size=2)
    labelled = sessions_frame(n_sessions=3, n_steps=4)
    with pytest.raises(DatasetError, match=r"schema.action_size is 4, but column 'automation' has 3 labels"):
        read(tmp_path, labelled, action_size=4)


def test_drop_episodes_drops_only_the_episodes_with_bad_values(tmp_path):
    frame = sessions_frame(n_sessions=4, n_steps=4)
    frame.loc[5, "hr"] = np.nan  # session s1
    path = tmp_path / "s.csv"
    frame.to_csv(path, index=False)
    schema = TableSchemaConfig.model_validate(SCHEMA)
    data = read_user_file(path, schema, on_invalid="drop_episodes")
    assert data.frame["session_id"].unique().tolist() == ["s0", "s2", "s3"] and data.n_transitions == 12
    with pytest.raises(DatasetError, match="column 'hr': 1 value"):
        read_user_file(path, schema)


def test_a_canonical_table_reads_the_same_as_a_collected_one(tmp_path, schema):
    path = tmp_path / "dataset.parquet"
    make_frame().to_parquet(path)
    path.with_name("schema.json").write_text(schema.model_dump_json())
    collected, own = load_dataset(path), read_user_file(path, schema)
    assert own.fingerprint == collected.fingerprint and own.frame.equals(collected.frame)


def test_the_issue_s_config_gives_one_candidate_per_group_combination(tmp_path):
    cfg = load_config(write_config(tmp_path, sessions_frame()))
    assert [(c.name, c.groups) for c in cfg.candidates] == [
        ("task", ["task"]), ("physio", ["physio"]), ("task+physio", ["task", "physio"])]
    assert "6 episodes" in validate(cfg)
    picked = load_config(write_config(tmp_path, None), [
        "candidates={from_groups: [[task], [task, physio]], include_random: true}"])
    assert [(c.name, c.policy) for c in picked.candidates] == [
        ("task", "cql"), ("task+physio", "cql"), ("random", "random")]
