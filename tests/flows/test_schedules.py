"""Scheduled and deployed studies on a real `prefect server start` (SQLite), and reuse across scheduled runs."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml
from mlflow import MlflowClient
from prefect.client.orchestration import get_client
from prefect.deployments import run_deployment
from prefect.exceptions import ObjectNotFound
from prefect.settings import PREFECT_API_URL, temporary_settings

from rlformulate import load_config
from rlformulate.flows.scheduled import scheduled_study
from tests.flows.stack import ROOT, prefect_server
from tests.flows.tiny import QUICK, TINY

pytestmark = pytest.mark.slow
DIVERGE = "candidates.1.train={learning_rate: 1.0e+30}"  # S_more: CQL blows up to NaN in its first epoch
TERMINAL = {"COMPLETED", "FAILED", "CRASHED", "CANCELLED"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with prefect_server(tmp_path_factory.mktemp("prefect-server")) as url:
        yield url


def serve(api_url: str, cwd: Path, *args: str) -> subprocess.Popen:
    # the served runs train on threads: the process pool is tested elsewhere (test_cli_run, test_failures, ...)
    sets = [a for s in TINY + ["runtime.task_runner=thread"] for a in ("--set", s)]
    env = {**os.environ, "PREFECT_API_URL": api_url, "PREFECT_RUNNER_POLL_FREQUENCY": "2"}
    return subprocess.Popen([sys.executable, "-m", "rlformulate.cli", "serve", str(QUICK), *sets, *args], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(proc: subprocess.Popen) -> str:
    """SIGTERM, as a scheduler or `kill` stops a service: a clean exit within a minute."""
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-3000:]
    shutdown = out.rpartition("SIGTERM received")[2]
    assert "rlformulate: serve stopped" in shutdown and "Traceback" not in shutdown, out[-3000:]
    return out


def deployment_runs(api_url: str, name: str, proc: subprocess.Popen, until, timeout: float = 420):
    """Poll the server for the deployment's flow runs until ``until(runs)``; returns them."""
    deadline = time.monotonic() + timeout
    with temporary_settings(updates={PREFECT_API_URL: api_url}), get_client(sync_client=True) as client:
        while True:
            assert proc.poll() is None, proc.communicate()[0][-3000:]
            try:
                dep = client.read_deployment_by_name(f"scheduled-study/{name}")
            except ObjectNotFound:  # serve has not created it yet
                dep = None
            runs = [r for r in client.read_flow_runs() if r.deployment_id == dep.id] if dep else []
            if dep and until(runs):
                return dep, runs
            assert time.monotonic() < deadline, [(r.name, r.state_type) for r in runs]
            time.sleep(2)


def test_served_schedule_fires_and_the_second_run_reuses_every_candidate(server, tmp_path):
    proc = serve(server, tmp_path, "--interval", "10", "--set", "name=sched-tiny")
    try:
        completed = lambda runs: sum(r.state_type.value == "COMPLETED" for r in runs) >= 2  # noqa: E731
        dep, runs = deployment_runs(server, "sched-tiny", proc, completed)
    finally:
        out = stop(proc)
    assert not [r for r in runs if r.state_type.value in ("FAILED", "CRASHED")], out[-3000:]
    assert dep.parameters["config"] == str(QUICK) and dep.parameters["output_dir"] == str(tmp_path / "outputs")
    with temporary_settings(updates={PREFECT_API_URL: server}), get_client(sync_client=True) as client:
        assert client.read_deployment(dep.id).paused  # the schedule pauses when serve stops

    result = json.loads((tmp_path / "outputs/sched-tiny/result.json").read_text())
    assert result["prefect"]["deployment"] == "sched-tiny" and result["prefect"]["flow_run_id"]
    uri = result["mlflow"]["tracking_uri"]
    client = MlflowClient(uri)
    parents = client.search_runs([result["mlflow"]["experiment_id"]], "tags.`prefect.deployment` = 'sched-tiny'",
                                 order_by=["attributes.start_time ASC"])
    finished = [p for p in parents if p.info.status == "FINISHED"]
    assert len(finished) >= 2
    # the run in flight when SIGTERM came (if any) was cancelled: no MLflow run is left RUNNING
    assert client.search_runs([result["mlflow"]["experiment_id"]], "attributes.status = 'RUNNING'") == []
    first, last = finished[0], finished[-1]
    kids = lambda p: client.search_runs([p.info.experiment_id], f"tags.mlflow.parentRunId = '{p.info.run_id}'")  # noqa: E731
    assert all("rlformulate.reused_from" not in r.data.tags for r in kids(first))
    reused = kids(last)
    assert sorted(r.data.tags["rlformulate.candidate"] for r in reused) == ["S_less", "S_more", "S_orig"]
    assert all(r.info.status == "FINISHED" and "rlformulate.reused_from" in r.data.tags for r in reused)
    if result["mlflow"]["parent_run_id"] == last.info.run_id:
        assert all(c["reused"] for c in result["candidates"])  # nothing was retrained


def test_a_deployed_run_with_a_failing_candidate_ends_failed_with_its_result_written(server, tmp_path):
    proc = serve(server, tmp_path, "--set", "name=sched-fail", "--set", DIVERGE)
    try:
        deployment_runs(server, "sched-fail", proc, lambda runs: True, timeout=120)  # the deployment exists
        with temporary_settings(updates={PREFECT_API_URL: server}):
            run = run_deployment("scheduled-study/sched-fail", timeout=0)
        done = lambda runs: any(r.id == run.id and r.state_type.value in TERMINAL for r in runs)  # noqa: E731
        _, runs = deployment_runs(server, "sched-fail", proc, done)
    finally:
        stop(proc)
    state = next(r for r in runs if r.id == run.id).state
    assert state.type.value == "FAILED", state
    assert "1 of 3 candidates failed (S_more)" in state.message
    result = json.loads((tmp_path / "outputs/sched-fail/result.json").read_text())
    by = {c["name"]: c["status"] for c in result["candidates"]}
    assert by == {"S_orig": "finished", "S_more": "failed", "S_less": "finished"}
    assert result["selected"] in ("S_orig", "S_less") and result["prefect"]["deployment"] == "sched-fail"
    parent = MlflowClient(result["mlflow"]["tracking_uri"]).get_run(result["mlflow"]["parent_run_id"])
    assert parent.info.status == "FAILED" and parent.data.tags["prefect.deployment"] == "sched-fail"


def test_scheduled_runs_reuse_on_unchanged_data_and_retrain_on_changed_data(prefect_api, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = str(tmp_path / "outputs")

    def run(*extra):
        result = scheduled_study(config=str(QUICK), overrides=TINY + ["runtime.task_runner=thread", *extra],
                                 output_dir=out)
        return [c["reused"] for c in result["candidates"]], result

    assert run("name=col")[0] == [False] * 3
    assert run("name=col")[0] == [True] * 3  # unchanged collect config: the stored table, every candidate reused
    assert run("name=col", "dataset.collect.seed=1")[0] == [False] * 3  # a changed collect config: new data

    table = Path(run("name=col")[1]["dataset"]["path"])
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "schema.json").write_text((table.parent / "schema.json").read_text())
    pd.read_parquet(table).to_parquet(logs / "day.parquet")
    file_source = ["name=file", "dataset.source=file", f"dataset.path={logs / 'day.parquet'}", "dataset.collect=null"]
    assert run(*file_source)[0] == [False] * 3
    assert run(*file_source)[0] == [True] * 3
    frame = pd.read_parquet(logs / "day.parquet")
    frame.loc[frame.index[:50], "r.state_shaping"] += 1.0  # the same file, rewritten with other content
    frame.to_parquet(logs / "day.parquet")
    assert run(*file_source)[0] == [False] * 3


def test_prefect_yaml_deploys_every_paper_scale_config(server):
    env = {**os.environ, "PREFECT_API_URL": server}
    prefect = [str(Path(sys.executable).parent / "prefect"), "--no-prompt"]
    subprocess.run([*prefect, "work-pool", "create", "rlformulate", "--type", "process", "--overwrite"], env=env,
                   check=True, capture_output=True, timeout=120)
    proc = subprocess.run([*prefect, "deploy", "--all"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    declared = yaml.safe_load((ROOT / "prefect.yaml").read_text())["deployments"]
    paper_scale = sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("configs/*/*.yaml")
                         if ".quick." not in p.name and p.parent.name != "examples")  # examples: a user's own file
    assert sorted(d["parameters"]["config"] for d in declared if "quick" not in d["name"]) == paper_scale
    with temporary_settings(updates={PREFECT_API_URL: server}), get_client(sync_client=True) as client:
        for d in declared:
            dep = client.read_deployment_by_name(f"scheduled-study/{d['name']}")
            assert dep.entrypoint == "flows/scheduled.py:scheduled_study" and dep.work_pool_name == "rlformulate"
            assert dep.parameters["config"] == d["parameters"]["config"]
            assert dep.global_concurrency_limit.limit == 1
            load_config(ROOT / dep.parameters["config"])  # every deployed config loads
        nightly = client.read_deployment_by_name("scheduled-study/lunarlander-state-space")
        assert [(s.schedule.cron, s.active) for s in nightly.schedules] == [("0 2 * * *", True)]
        assert client.read_deployment_by_name("scheduled-study/matb-reward").schedules == []


@pytest.mark.parametrize("args, message", [
    (["--cron", "61 * * * *"], "--cron '61 * * * *': not a valid cron schedule (Invalid cron string"),
    (["--interval", "-3"], "--interval -3: must be a positive number of seconds"),
])
def test_serve_rejects_a_bad_schedule_before_starting_anything(tmp_path, args, message):
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "serve", str(QUICK), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "outputs/.prefect/server.log").exists()  # no server was started
