import numpy as np
import pytest

from rlformulate.data.table import (
    DatasetError,
    fingerprint_frame,
    load_dataset,
    to_mdp_dataset,
    validate_frame,
)
from tests.conftest import make_frame


def test_valid_frame_passes(schema):
    validate_frame(make_frame(), schema, "t")


@pytest.mark.parametrize(
    "mutate, expect",
    [
        (lambda f: f.drop(columns=["r.cost"]), "missing column(s) ['r.cost']"),
        (lambda f: f.assign(action=f["action"].where(f.index != 2, 7)), "column 'action', row 2"),
        (lambda f: f.assign(truncated=f["truncated"] | (f.index == 2)), "row 2: terminal and truncated"),
        (lambda f: f.assign(terminal=f["terminal"] & (f.index != 2)), "row 2: the episode's last step"),
        (lambda f: f.assign(step=f["step"].where(f.index != 4, 5)), "column 'step', row 4"),
        (lambda f: f.assign(a=f["a"].where(f.index != 5, np.nan)), "column 'a', row 5"),
        (lambda f: f.assign(behavior_prob=0.0), "column 'behavior_prob', row 0"),
    ],
)
def test_bad_tables_name_the_column_and_row(schema, mutate, expect):
    with pytest.raises(DatasetError) as err:
        validate_frame(mutate(make_frame()), schema, "t")
    assert expect in str(err.value)


def test_fingerprint_is_content_based(schema):
    a, b = make_frame(seed=1), make_frame(seed=1)
    assert fingerprint_frame(a, schema) == fingerprint_frame(b, schema)
    b.loc[3, "a"] += 1e-3
    assert fingerprint_frame(a, schema) != fingerprint_frame(b, schema)
    assert fingerprint_frame(a, schema).startswith("sha256:") and len(fingerprint_frame(a, schema)) == 71


def test_load_parquet_and_csv_round_trip(schema, tmp_path):
    frame = make_frame()
    frame.to_parquet(tmp_path / "d.parquet")
    frame.to_csv(tmp_path / "d.csv", index=False)
    p = load_dataset(tmp_path / "d.parquet", schema)
    c = load_dataset(tmp_path / "d.csv", schema)
    assert p.n_transitions == 7 and p.n_episodes == 2
    assert p.initial_rows().tolist() == [0, 3]
    assert c.n_transitions == 7
    with pytest.raises(DatasetError, match="no column schema"):
        load_dataset(tmp_path / "d.parquet")


def test_mdp_dataset_terminal_timeout_and_action_size(dataset):
    obs = dataset.frame[["a", "b", "c"]].to_numpy(np.float32)
    mdp = to_mdp_dataset(obs, dataset, np.arange(7, dtype=np.float32))
    # action_size comes from the schema, not from the largest action seen (only 0/1 appear)
    assert mdp.dataset_info.action_size == 4
    eps = mdp.episodes
    assert len(eps) == 2
    assert eps[0].terminated and not eps[1].terminated
    # d3rlpy: a terminal episode keeps all 3 transitions; a timeout episode loses its last one
    assert eps[0].transition_count == 3
    assert eps[1].transition_count == 3
    np.testing.assert_allclose(eps[1].rewards.ravel(), [3, 4, 5, 6])
