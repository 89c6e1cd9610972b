"""The fan-out on Dask through prefect-dask: a real distributed.LocalCluster, and a bad scheduler address."""

import json
import subprocess
import sys

import pytest
from mlflow import MlflowClient

from tests.flows.stack import free_port
from tests.flows.tiny import QUICK, TINY

pytestmark = pytest.mark.slow


def run_cli(*sets, cwd):
    args = [a for s in TINY + list(sets) for a in ("--set", s)]
    return subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(QUICK), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_candidates_run_on_a_local_dask_cluster(tmp_path):
    proc = run_cli("name=dask-tiny", "runtime.task_runner=dask", "runtime.dask.n_workers=2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((tmp_path / "outputs/dask-tiny/result.json").read_text())
    assert [c["status"] for c in result["candidates"]] == ["finished"] * 3
    assert result["config"]["runtime"]["task_runner"] == "dask"
    assert "LocalCluster" in proc.stdout + proc.stderr  # prefect-dask reports the cluster it started
    client = MlflowClient(f"sqlite:///{tmp_path / 'outputs/mlflow.db'}")
    kids = client.search_runs([result["mlflow"]["experiment_id"]],
                              f"tags.mlflow.parentRunId = '{result['mlflow']['parent_run_id']}'")
    workers = {r.data.tags["rlformulate.worker"] for r in kids}  # the Dask worker that ran each candidate
    assert len(kids) == 3 and 1 <= len(workers) <= 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    assert "Starting temporary server" not in proc.stdout + proc.stderr  # the Dask workers shared the CLI's API


def test_a_bad_scheduler_address_is_rejected_before_anything_runs(tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    proc = run_cli("name=dask-bad", "runtime.task_runner=dask", f"runtime.dask.address={address}", cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert f"runtime.dask.address '{address}': no Dask scheduler answered" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "outputs/datasets").exists() and not (tmp_path / "outputs/dask-bad").exists()
