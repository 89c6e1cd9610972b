"""Issue 18, item 9 (library side): every MLflow run records what produced it.

The flow side (same config and seed, same numbers, on the thread and the process runner; the
tags, the seed and the resolved config on real parent and child runs) is
tests/flows/test_reproducibility.py.
"""

from importlib.metadata import version as installed

from mlflow import MlflowClient

from rlformulate import tracking
from rlformulate.fingerprint import source_fingerprint
from rlformulate.version import __version__


def test_every_run_is_tagged_with_versions_and_the_source_fingerprint_and_a_copy_keeps_its_sources(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    exp = tracking.get_or_create_experiment(uri, "s", artifact_location=(tmp_path / "art").as_uri())
    parent = tracking.start_run(uri, exp, "s/run", {"rlformulate.study": "s"})
    child = tracking.start_run(uri, exp, "s/a/0", {"rlformulate.candidate": "a"}, parent_run_id=parent)
    client = MlflowClient(uri)
    for run_id in (parent, child):
        tags = client.get_run(run_id).data.tags
        assert tags["rlformulate.version"] == __version__
        assert tags["rlformulate.source"] == source_fingerprint() and len(source_fingerprint()) == 16
        for package in ("torch", "d3rlpy", "prefect", "mlflow", "gymnasium", "numpy"):
            assert tags[f"rlformulate.versions.{package}"] == installed(package)
    assert client.get_run(child).data.tags["rlformulate.candidate"] == "a"
    # a result made by other code and reused: its copy says what made the numbers, not what copied them
    tracking.set_tags(uri, child, {"rlformulate.source": "0123456789abcdef"})
    tracking.end_run(uri, child, "FINISHED")
    copy = tracking.copy_run(uri, child, exp, parent, "s/a/0", {"rlformulate.reused_from": child})
    tags = client.get_run(copy).data.tags
    assert tags["rlformulate.source"] == "0123456789abcdef" and tags["rlformulate.reused_from"] == child
    assert tags["rlformulate.versions.torch"] == installed("torch")
