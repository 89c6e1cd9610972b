"""ope.bootstrap.cluster: the rows of whole clusters, the clusters' means as the units, and clear errors."""

import numpy as np
import pytest

from rlformulate.config.load import ConfigError
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean, bootstrap_episode_rows, bootstrap_mean, cluster_means
from rlformulate.ope.clusters import resampled_units, row_clusters
from tests.mdp import logged_dataset


def table(participants: list, lengths: list[int]):
    """Episode e has lengths[e] steps and participant participants[e]."""
    rows = []
    for e, (p, n) in enumerate(zip(participants, lengths)):
        for t in range(n):
            rows.append({"episode": e, "step": t, "x": float(e), "action": 0, "r.task": 1.0, "terminal": t == n - 1,
                         "truncated": False, "behavior_prob": 1.0, "participant": p})
    return logged_dataset(rows, ["x"], 2, "clusters")


def test_cluster_means_by_hand():
    values = np.array([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 6.0, 2.0]])
    labels = np.array(["b", "a", "b", "a"])  # a: units 1, 3; b: units 0, 2; columns in sorted label order
    assert cluster_means(values, labels).tolist() == [[3.0, 2.0], [1.0, 3.0]]
    with pytest.raises(ValueError, match="n labels"):
        cluster_means(values, labels[:3])


def test_a_cluster_resample_holds_whole_clusters_in_their_logged_order():
    data = table(["p1", "p2", "p1", "p3"], [2, 3, 1, 2])  # p1's rows: 0, 1 (episode 0) and 5 (episode 2)
    labels = row_clusters(data, "participant")
    assert labels.tolist() == ["p1", "p1", "p2", "p2", "p2", "p1", "p3", "p3"]
    whole = {"p1": [0, 1, 5], "p2": [2, 3, 4], "p3": [6, 7]}
    for seed in range(20):
        rows = bootstrap_episode_rows(labels, np.random.default_rng(seed)).tolist()
        chunks, i = [], 0
        while i < len(rows):
            p = labels[rows[i]]
            chunks.append(rows[i:i + len(whole[p])])
            i += len(whole[p])
        assert all(c == whole[labels[c[0]]] for c in chunks) and len(chunks) == 3


def test_the_clusters_are_the_units_of_the_interval():
    data = table(["a", "a", "b", "c", "c", "c"], [1] * 6)  # one initial state per episode
    fits = np.array([[1.0, 3.0, 5.0, 0.0, 3.0, 6.0]])  # cluster means: a 2, b 5, c 3
    units = resampled_units(fits, data, row_clusters(data, "participant"))
    assert units.tolist() == [[2.0, 5.0, 3.0]]
    assert bootstrap_ensemble_mean(units, 500, 0.9, seed=1) == bootstrap_mean(np.array([2.0, 5.0, 3.0]), 500, 0.9, seed=1)
    assert resampled_units(fits, data, None) is fits  # no cluster: the initial states, unchanged


@pytest.mark.parametrize("participants, column, message", [
    (["a", "b"], "person", "has no column 'person'; its columns are episode, step, x,"),
    (["a", None], "participant", "column 'participant' is empty at row 2"),
    (["a", "a"], "participant", "has a single value; a cluster bootstrap needs at least 2 clusters"),
])
def test_a_bad_cluster_column_names_the_field(participants, column, message):
    data = table(participants, [2, 2])
    with pytest.raises(ConfigError, match=f"^ope.bootstrap.cluster: .*{message}"):
        row_clusters(data, column)


def test_an_episode_split_between_clusters_is_refused():
    data = table(["a", "b", "b"], [2, 2, 1])
    data.frame.loc[1, "participant"] = "b"  # episode 0's second step
    with pytest.raises(ConfigError, match="ope.bootstrap.cluster: episode 0 has 2 values of 'participant'; "
                                          "a cluster must hold whole episodes"):
        row_clusters(data, "participant")


def test_a_study_with_a_missing_cluster_column_exits_2_before_writing_anything(tmp_path, monkeypatch, capsys):
    import yaml

    from rlformulate.cli import main
    from tests.data.test_user_file_rejected import run_rejected
    from tests.own_logs import sessions_frame, write_config

    config = write_config(tmp_path, sessions_frame().assign(user=lambda f: f["session_id"].str[-1].astype(int) % 2))
    cfg = yaml.safe_load(config.read_text())
    cfg["ope"] = {"bootstrap": {"cluster": "person"}}
    config.write_text(yaml.safe_dump(cfg))
    err = run_rejected(tmp_path, monkeypatch, capsys, config)
    assert "ope.bootstrap.cluster: the logged table has no column 'person'" in err
    cfg["ope"]["bootstrap"]["cluster"] = "user"  # a column of the user's file that is in no schema role
    config.write_text(yaml.safe_dump(cfg))
    assert main(["validate", str(config)]) == 0
