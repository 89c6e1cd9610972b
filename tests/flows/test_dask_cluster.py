"""Studies on an existing Dask scheduler: workers that share no disk with the flow, and a worker killed mid-candidate.

The scheduler and its worker are the ``dask scheduler`` / ``dask worker`` commands of the
compose file's ``dask`` profile, started on loopback; the worker runs in its own working and
temporary directories. In the first test it also runs in a mount namespace in which the flow's
output directory and the MLflow server's artifact store are empty tmpfs mounts: the dataset must
reach it by content, and its policies and plots must go through the tracking server.
"""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from distributed import Client
from mlflow import MlflowClient

from rlformulate.data.table import load_dataset
from tests.components import mount_namespace
from tests.flows.stack import (
    dask_scheduler,
    dask_worker,
    mlflow_server,
    wait_for_workers,
)
from tests.flows.tiny import QUICK, TINY

REWARD_QUICK = QUICK.with_name("reward.quick.yaml")

pytestmark = pytest.mark.slow


def cli(*args, cwd, sets=()):
    flags = [a for s in TINY + list(sets) for a in ("--set", s)]
    return subprocess.Popen([sys.executable, "-m", "rlformulate.cli", *args[:1], *args[1:], *flags], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)


def children(uri: str, result: dict) -> list:
    return MlflowClient(uri).search_runs([result["mlflow"]["experiment_id"]],
                                         f"tags.mlflow.parentRunId = '{result['mlflow']['parent_run_id']}'")


def test_a_worker_that_shares_no_disk_fetches_the_dataset_and_sends_policies_through_mlflow(tmp_path, shared_api):
    mount_namespace()  # skips, or fails under CI=true, naming the mount namespace when unshare --mount is refused
    flow, server, worker = tmp_path / "flow", tmp_path / "server", tmp_path / "worker"
    flow.mkdir()
    worker_env = {"TMPDIR": str(worker / "tmp"), "RLFORMULATE_CACHE_DIR": str(worker / "cache"),
                  "RLFORMULATE_OUTPUT_DIR": str(worker / "outputs")}
    (worker / "tmp").mkdir(parents=True)
    with mlflow_server(server) as uri, dask_scheduler(tmp_path / "scheduler.log") as address, \
            dask_worker(address, worker, worker_env, hide=[flow, server]):
        workers = wait_for_workers(address, 1)
        with Client(address) as client:  # what the worker sees
            seen = client.run(lambda: (os.getcwd(), os.path.exists(str(flow / "outputs")), os.listdir(str(server))))
        assert list(seen.values()) == [(str(worker), False, [])]

        proc = cli("run", str(QUICK), "--tracking-uri", uri, cwd=flow,
                   sets=["name=nodisk", "runtime.task_runner=dask", f"runtime.dask.address={address}"])
        output, _ = proc.communicate(timeout=400)
        assert proc.returncode == 0, output[-4000:]

        result = json.loads((flow / "outputs/nodisk/result.json").read_text())
        assert [c["status"] for c in result["candidates"]] == ["finished"] * 3
        kids = children(uri, result)
        assert sorted(r.data.tags["rlformulate.candidate"] for r in kids) == ["S_less", "S_more", "S_orig"]
        assert {r.data.tags["rlformulate.worker"] for r in kids} == set(workers)  # every candidate ran there
        assert {r.info.status for r in kids} == {"FINISHED"}

        # the dataset reached the worker by content: its cache holds the flow's table
        fp = result["dataset"]["fingerprint"]
        cached = worker / "cache/datasets" / fp.split(":")[1][:32] / "dataset.parquet"
        assert cached.is_file() and load_dataset(cached).fingerprint == fp
        assert result["dataset"]["path"].startswith(str(flow / "outputs/datasets/"))
        assert not (worker / "outputs").exists()

        # policies and plots went through the server: they are in its artifact store, which the worker cannot see
        stored = [p for p in (server / "artifacts").rglob("*") if p.is_file()]
        assert sum(p.name == "policy.d3" for p in stored) >= 3  # one per candidate
        assert sum(p.name == "state_utilization.png" for p in stored) >= 3
        # and the flow brought the policies back into its own study directory
        for c in result["candidates"]:
            assert c["policy_dir"].startswith(str(flow / "outputs/nodisk/policies/"))
            assert (Path(c["policy_dir"]) / "policy.d3").is_file()
        assert result["champion"]["model"] == "nodisk-policy"

        # a reward study on the same worker: pi+, which the flow trained, reaches it by content too
        proc = cli("run", str(REWARD_QUICK), "--tracking-uri", uri, cwd=flow,
                   sets=["name=nodisk-reward", "bad=random", "validation.train={}", "runtime.task_runner=dask",
                         f"runtime.dask.address={address}"])
        output, _ = proc.communicate(timeout=400)
        assert proc.returncode == 0, output[-4000:]
        result = json.loads((flow / "outputs/nodisk-reward/result.json").read_text())
        assert [c["status"] for c in result["candidates"]] == ["finished"] * 4
        assert {r.data.tags["rlformulate.worker"] for r in children(uri, result)} == set(workers)
        good = result["policies"]["good"]["handle"]
        assert good["path"].startswith(str(flow / "outputs/nodisk-reward/"))  # the flow's path, hidden from the worker
        fetched = list((worker / "cache/files").rglob("*.d3"))
        assert len(fetched) == 1 and "sha256:" + hashlib.sha256(fetched[0].read_bytes()).hexdigest() == good["fingerprint"]


@contextmanager
def killed_mid_candidate(tmp_path, allowed_failures: int, after_finished: int = 0):
    """The tiny study on a 1-worker scheduler, the worker process SIGKILLed while a candidate trains
    (once ``after_finished`` candidates have finished).

    Yields ``(exit code, output, result, tracking URI, the killed candidate, its worker)`` with the
    scheduler still up (a rerun reads its address from the study's config).
    """
    env = {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": str(allowed_failures)}  # Dask's retries of a lost task
    uri = f"sqlite:///{tmp_path / 'outputs/mlflow.db'}"
    with dask_scheduler(tmp_path / "scheduler.log", env) as address, \
            dask_worker(address, tmp_path / "worker", {"TMPDIR": str(tmp_path)}):
        wait_for_workers(address, 1)
        sets = ["name=killed", "runtime.task_runner=dask", f"runtime.dask.address={address}",
                "train.n_steps=1500", "train.n_steps_per_epoch=500"]
        proc = cli("run", str(QUICK), cwd=tmp_path, sets=sets)
        deadline, training = time.time() + 300, []
        while time.time() < deadline and not training:
            time.sleep(0.5)
            record = tmp_path / "outputs/killed/run.json"
            if record.is_file():
                rec = json.loads(record.read_text())
                runs = MlflowClient(uri).search_runs([rec["experiment_id"]],
                                                     f"tags.mlflow.parentRunId = '{rec['parent_run_id']}'")
                if sum(r.info.status == "FINISHED" for r in runs) >= after_finished:
                    # an epoch logged: the candidate is training
                    training = [r for r in runs if r.info.status == "RUNNING" and r.data.metrics]
        assert training, "no candidate started training in time"
        victim, where = training[0].data.tags["rlformulate.candidate"], training[0].data.tags["rlformulate.worker"]
        with Client(address) as client:
            pid = client.run(os.getpid)[where]
        os.kill(pid, signal.SIGKILL)  # the worker process; its nanny starts a new one
        output, _ = proc.communicate(timeout=300)
        result = json.loads((tmp_path / "outputs/killed/result.json").read_text())
        yield proc.returncode, output, result, uri, victim, where


def test_a_killed_worker_task_is_run_again_by_dask(tmp_path, shared_api):
    with killed_mid_candidate(tmp_path, allowed_failures=3) as (code, output, result, uri, victim, where):
        pass
    assert code == 0, output[-4000:]
    assert [c["status"] for c in result["candidates"]] == ["finished"] * 3
    runs = [r for r in children(uri, result) if r.data.tags["rlformulate.candidate"] == victim]
    by = {r.info.status: r for r in runs}
    assert sorted(by) == ["FINISHED", "KILLED"] and len(runs) == 2
    assert by["KILLED"].data.tags["rlformulate.worker"] == where
    assert by["KILLED"].data.tags["rlformulate.error"] == f"interrupted: {where} stopped during the run"
    assert by["FINISHED"].data.tags["rlformulate.worker"] != where  # the nanny's new worker process
    assert "RUNNING" not in {r.info.status for r in children(uri, result)}
    assert MlflowClient(uri).get_run(result["mlflow"]["parent_run_id"]).info.status == "FINISHED"


def test_a_killed_worker_fails_its_candidate_alone_and_rerun_completes_it(tmp_path, shared_api):
    # Dask fails every task the dead worker held (its running one and the next, sent ahead): kill the last one
    with killed_mid_candidate(tmp_path, allowed_failures=0, after_finished=2) as (code, output, result, uri, victim,
                                                                                 where):
        assert code == 1, output[-4000:]
        by = {c["name"]: c for c in result["candidates"]}
        assert by[victim]["status"] == "failed" and "KilledWorker" in by[victim]["error"], by[victim]
        assert all(c["status"] == "finished" for n, c in by.items() if n != victim), by
        killed = MlflowClient(uri).get_run(by[victim]["mlflow_run_id"])
        assert killed.info.status == "KILLED" and killed.data.tags["rlformulate.worker"] == where
        assert "RUNNING" not in {r.info.status for r in children(uri, result)}

        # rerun on the same scheduler (the study's config names it): only the killed candidate is trained again
        rerun = subprocess.run([sys.executable, "-m", "rlformulate.cli", "rerun", str(tmp_path / "outputs/killed")],
                               cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout[-3000:] + rerun.stderr[-3000:]
    again = json.loads((tmp_path / "outputs/killed/result.json").read_text())
    assert again["mlflow"]["parent_run_id"] == result["mlflow"]["parent_run_id"]
    assert {c["name"]: c["reused"] for c in again["candidates"]} == {n: n != victim for n in by}
    finished = [r.data.tags["rlformulate.candidate"] for r in children(uri, again) if r.info.status == "FINISHED"]
    assert sorted(finished) == sorted(by)
    assert "RUNNING" not in {r.info.status for r in children(uri, again)}
