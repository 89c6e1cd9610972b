"""Issue 18, item 9: the same config and seed give the same dataset and the same numbers, on either runner.

Numbers are compared exactly: on CPU, with one torch thread per worker (``runtime.torch_threads``,
the default 1), a candidate's fits are bit-for-bit repeatable when its draws from numpy's and
torch's generators are its own. Every MLflow run records what produced it: rlformulate's version
and source fingerprint, the package versions, the seed, and (parent and child) the resolved config.
"""

import json
from importlib.metadata import version as installed

import pytest
from mlflow import MlflowClient

from rlformulate.fingerprint import source_fingerprint
from rlformulate.flows.state_space import run_state_space_study
from rlformulate.tracking.runs import PROVENANCE_PACKAGES
from rlformulate.version import __version__
from tests.flows.tiny import tiny_config

pytestmark = pytest.mark.slow


# two candidates: the fewest that can run at once
TWO = "candidates=[{name: S_orig, features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]}, " \
      "{name: S_less, features: [vx, vy, angle, angular_velocity, left_leg, right_leg]}]"


def _study(root, label: str, *extra: str):
    out = root / label
    out.mkdir()
    uri = f"sqlite:///{out / 'mlflow.db'}"
    cfg = tiny_config("name=repro", TWO, "ground_truth.episodes=2", "ground_truth.n_envs=2", *extra)
    return cfg, run_state_space_study(cfg, out, uri, (out / "mlartifacts").as_uri()).result(), uri


def _numbers(result: dict) -> dict:
    """What a study measured: the dataset's fingerprint, and per candidate its OPE, ground truth and SU."""
    return {"dataset": result["dataset"]["fingerprint"],
            **{c["name"]: (c["status"], c["ope"], c["ground_truth"], c.get("state_utilization"))
               for c in result["candidates"]}}


def test_the_same_seed_gives_the_same_numbers_on_threads_twice_and_on_processes(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    cfg, threads, uri = _study(tmp_path, "threads", "runtime.task_runner=thread", "runtime.max_workers=2")
    _, processes, _ = _study(tmp_path, "processes", "runtime.task_runner=process", "runtime.max_workers=2")
    assert all(c["status"] == "finished" and not c["reused"] for c in threads["candidates"] + processes["candidates"])
    # each output directory collected its own dataset, and each study trained its own candidates
    assert _numbers(processes) == _numbers(threads)  # two runs of one config and seed: the same numbers
    _, other_seed, _ = _study(tmp_path, "seed-1", "runtime.task_runner=thread", "seed=1")
    assert _numbers(other_seed)["S_orig"][1] != _numbers(threads)["S_orig"][1]  # the seed does reach the fits

    client = MlflowClient(uri)
    parent = client.get_run(threads["mlflow"]["parent_run_id"])
    runs = [parent] + [client.get_run(c["mlflow_run_id"]) for c in threads["candidates"]]
    resolved = cfg.model_dump(mode="json", by_alias=True)
    for run in runs:
        tags = run.data.tags
        assert tags["rlformulate.version"] == __version__ and tags["rlformulate.source"] == source_fingerprint()
        for package in ("torch", "d3rlpy", "prefect", "mlflow", "gymnasium", "numpy"):
            assert package in PROVENANCE_PACKAGES and tags[f"rlformulate.versions.{package}"] == installed(package)
        assert tags["rlformulate.seed"] == str(cfg.seed)
        path = client.download_artifacts(run.info.run_id, "config.json", str(tmp_path / run.info.run_id))
        assert json.loads(open(path).read()) == resolved
    assert parent.data.params["seed"] == str(cfg.seed)
