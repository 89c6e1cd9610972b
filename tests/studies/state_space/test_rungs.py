"""One rung of a search, trained for real on a small table: a checkpoint a killed run saved is scored, not retrained."""

from rlformulate import load_config
from rlformulate.studies.state_space.rungs import checkpoint_dir, train_rung
from tests.flows.tiny import QUICK, TINY


def config():
    return load_config(QUICK, TINY + ["candidates=[{name: A, features: [a, b]}, {name: B, features: [c]}]",
                                      "search.strategy=successive_halving", "search.min_steps=100",
                                      "search.max_steps=400", "train.n_steps=400"])


def test_a_saved_rung_checkpoint_is_scored_again_without_training(dataset, tmp_path):
    cfg = config()
    first = train_rung(cfg, "A", dataset, 0, tmp_path, key="k0")
    policy = checkpoint_dir(tmp_path, "A", "k0", 0) / "policy.d3"
    assert first["policy_dir"] == str(policy.parent) and not first["reused_checkpoint"] and first["cql_steps"] == 100
    written = policy.stat().st_mtime_ns
    again = train_rung(cfg, "A", dataset, 0, tmp_path, key="k0")  # as a rerun after a kill between save and score
    assert again["reused_checkpoint"] and policy.stat().st_mtime_ns == written
    assert again["score"] == first["score"]  # the same policy, the same seeded FQE
    other = train_rung(cfg, "A", dataset, 0, tmp_path, key="k1")  # another key (changed data or config): trained anew
    assert not other["reused_checkpoint"]
