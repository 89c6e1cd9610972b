"""A collected table's key holds the collecting code: a changed simulator or collector is not served an old table."""

from pathlib import Path

from rlformulate import load_config
from rlformulate.data import sources

MATB = load_config(Path(__file__).resolve().parents[2] / "configs/matb/state_space.quick.yaml").dataset


def test_the_dataset_key_changes_with_the_collectors_and_simulators_source_only(monkeypatch):
    hashed = []

    def fingerprint(root):
        hashed.append(root.name)
        return edits.get(root.name, "unchanged")

    edits: dict[str, str] = {}
    monkeypatch.setattr(sources, "tree_fingerprint", fingerprint)
    keys = []
    for edit in ({}, {"envs": "recalibrated"}, {"collect": "fixed"}, {"fast": "new DDQN loop"}):
        edits.clear()
        edits.update(edit)
        sources.collector_fingerprint.cache_clear()
        keys.append(sources.collect_key(MATB))
    assert len(set(keys)) == 4  # each of those edits gives the table a new key
    assert set(hashed) == {"collect", "envs", "fast"}  # an estimator's module (ope/, studies/) is not part of it
    edits.clear()
    sources.collector_fingerprint.cache_clear()
    assert sources.collect_key(MATB) == sources.collect_key(MATB.model_copy()) == keys[0]  # same config and code
    sources.collector_fingerprint.cache_clear()
