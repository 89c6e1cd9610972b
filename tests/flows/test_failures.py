"""Failed candidates: isolation, retries, rerunning only what did not finish, crash safety."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from mlflow import MlflowClient

import rlformulate.studies.state_space.evaluate
from rlformulate.flows.state_space import run_state_space_study
from tests.flows.tiny import QUICK, TINY, tiny_config

pytestmark = pytest.mark.slow
DIVERGE = "candidates.1.train={learning_rate: 1.0e+30}"  # S_more: CQL blows up to NaN in its first epoch


@pytest.fixture
def store(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    out.mkdir()
    return out, f"sqlite:///{out / 'mlflow.db'}", (out / "mlartifacts").as_uri()


def children(uri, result, parent=None):
    client = MlflowClient(uri)
    parent = parent or result["mlflow"]["parent_run_id"]
    runs = client.search_runs([result["mlflow"]["experiment_id"]], f"tags.mlflow.parentRunId = '{parent}'")
    return [(r.data.tags["rlformulate.candidate"], r.info.status, r) for r in runs]


def finished_per_candidate(uri, result, parent=None):
    counts = {}
    for name, status, _ in children(uri, result, parent):
        counts[name] = counts.get(name, 0) + (status == "FINISHED")
    return counts


def test_diverging_candidate_fails_alone_and_a_fixed_rerun_retrains_only_it(store):
    out, uri, art = store
    cfg = tiny_config("name=div", DIVERGE, "runtime.task_runner=thread")
    result = run_state_space_study(cfg, out, uri, art).result()
    by = {c["name"]: c for c in result["candidates"]}
    assert by["S_more"]["status"] == "failed" and "diverged" in by["S_more"]["error"]
    assert by["S_orig"]["status"] == by["S_less"]["status"] == "finished"
    assert result["selected"] in ("S_orig", "S_less") and "S_more" not in result["ranking"]
    assert "p_best" not in by["S_more"]["ope"].get("fqe", {})  # P(best) among the finished candidates only
    assert by["S_orig"]["ope"]["fqe"]["p_best"] + by["S_less"]["ope"]["fqe"]["p_best"] == pytest.approx(1.0)
    assert "ope.p_best" not in MlflowClient(uri).get_run(by["S_more"]["mlflow_run_id"]).data.metrics
    assert json.loads((out / "div/result.json").read_text())["candidates"][1]["error"] == by["S_more"]["error"]
    failed_run = MlflowClient(uri).get_run(by["S_more"]["mlflow_run_id"])
    assert failed_run.info.status == "FAILED" and "diverged" in failed_run.data.tags["rlformulate.error"]
    assert MlflowClient(uri).get_run(result["mlflow"]["parent_run_id"]).info.status == "FAILED"
    assert json.loads((out / "div/run.json").read_text())["status"] == "incomplete"

    # the config is fixed: the same run reuses the two finished candidates and attaches to the same parent
    fixed = run_state_space_study(tiny_config("name=div", "runtime.task_runner=thread"), out, uri, art).result()
    again = {c["name"]: c for c in fixed["candidates"]}
    assert fixed["mlflow"]["parent_run_id"] == result["mlflow"]["parent_run_id"]
    assert [again[n]["reused"] for n in ("S_orig", "S_more", "S_less")] == [True, False, True]
    assert again["S_orig"]["mlflow_run_id"] == by["S_orig"]["mlflow_run_id"]
    without_p_best = lambda c: {k: v for k, v in c["ope"]["fqe"].items() if k != "p_best"}  # noqa: E731
    assert without_p_best(again["S_orig"]) == without_p_best(by["S_orig"])  # reused as it was
    # P(best) is recomputed at the fan-in among the three finished now, from the reused candidates' replicates too
    assert sum(again[n]["ope"]["fqe"]["p_best"] for n in again) == pytest.approx(1.0)
    assert again["S_orig"]["ope"]["fqe"]["p_best"] <= by["S_orig"]["ope"]["fqe"]["p_best"]
    assert MlflowClient(uri).get_run(again["S_orig"]["mlflow_run_id"]).data.metrics["ope.p_best"] == pytest.approx(
        again["S_orig"]["ope"]["fqe"]["p_best"])
    assert all(c["status"] == "finished" for c in fixed["candidates"])
    assert finished_per_candidate(uri, fixed) == {"S_orig": 1, "S_more": 1, "S_less": 1}
    assert MlflowClient(uri).get_run(fixed["mlflow"]["parent_run_id"]).info.status == "FINISHED"

    # a complete study run again is a new execution: new parent, nothing retrained, children copied over
    third = run_state_space_study(tiny_config("name=div", "runtime.task_runner=thread"), out, uri, art).result()
    assert third["mlflow"]["parent_run_id"] != fixed["mlflow"]["parent_run_id"]
    assert all(c["reused"] for c in third["candidates"])
    assert finished_per_candidate(uri, third) == {"S_orig": 1, "S_more": 1, "S_less": 1}
    for _, _, run in children(uri, third):
        assert run.data.tags["rlformulate.reused_from"] in {c["mlflow_run_id"] for c in fixed["candidates"]}
        assert "ope.fqe.value" in run.data.metrics
        name = run.data.tags["rlformulate.candidate"]
        assert run.data.metrics["ope.p_best"] == pytest.approx(
            next(c for c in third["candidates"] if c["name"] == name)["ope"]["fqe"]["p_best"])
    assert [c["ope"]["fqe"]["p_best"] for c in third["candidates"]] == [c["ope"]["fqe"]["p_best"]
                                                                        for c in fixed["candidates"]]


def test_retries_leave_one_finished_child_run(store, monkeypatch):
    out, uri, art = store
    real, calls = rlformulate.studies.state_space.evaluate.train_candidate, []

    def flaky(cfg, name, *args, **kwargs):
        calls.append(name)
        if name == "S_orig" and calls.count("S_orig") == 1:
            raise ConnectionError("worker lost (injected)")
        return real(cfg, name, *args, **kwargs)

    monkeypatch.setattr(rlformulate.studies.state_space.evaluate, "train_candidate", flaky)
    cfg = tiny_config("name=retry", "runtime.task_runner=thread", "runtime.retries=1", "runtime.retry_delay_seconds=[0]")
    result = run_state_space_study(cfg, out, uri, art).result()
    assert calls.count("S_orig") == 2
    assert all(c["status"] == "finished" for c in result["candidates"])
    statuses = sorted(s for name, s, _ in children(uri, result) if name == "S_orig")
    assert statuses == ["FAILED", "FINISHED"]
    assert finished_per_candidate(uri, result) == {"S_orig": 1, "S_more": 1, "S_less": 1}

    calls.clear()
    no_retry = tiny_config("name=retry2", "runtime.task_runner=thread", "runtime.retries=0")
    result = run_state_space_study(no_retry, out, uri, art).result()
    by = {c["name"]: c for c in result["candidates"]}
    assert by["S_orig"]["status"] == "failed" and "worker lost" in by["S_orig"]["error"]


def test_other_fqe_settings_score_the_trained_policies_again_without_training_them(store, monkeypatch):
    out, uri, art = store
    real, calls = rlformulate.studies.state_space.evaluate.train_candidate, []

    def counted(cfg, name, *args, **kwargs):
        calls.append(name)
        return real(cfg, name, *args, **kwargs)

    monkeypatch.setattr(rlformulate.studies.state_space.evaluate, "train_candidate", counted)
    first = run_state_space_study(tiny_config("name=refit", "runtime.task_runner=thread"), out, uri, art).result()
    assert sorted(calls) == ["S_less", "S_more", "S_orig"]

    calls.clear()
    other = tiny_config("name=refit", "runtime.task_runner=thread", "ope.fqe.n_steps=300", "ope.fqe.learning_rate=1e-4")
    second = run_state_space_study(other, out, uri, art).result()
    assert calls == []  # the policies are the first run's: only FQE and the rollouts ran again
    by, again = ({c["name"]: c for c in r["candidates"]} for r in (first, second))
    for name in ("S_orig", "S_more", "S_less"):
        assert again[name]["status"] == "finished" and again[name]["reused"] is False
        assert again[name]["policy_dir"] == by[name]["policy_dir"]
        assert again[name]["ope"]["fqe"]["value"] != by[name]["ope"]["fqe"]["value"]  # scored with the new FQE
        run = MlflowClient(uri).get_run(again[name]["mlflow_run_id"])
        assert run.data.tags["rlformulate.trained_in"] == by[name]["mlflow_run_id"]
        assert run.data.params["ope.fqe.n_steps"] == "300" and run.data.params["train.n_steps"] == "200"
        assert "policy" in {a.path for a in MlflowClient(uri).list_artifacts(run.info.run_id)}
    assert finished_per_candidate(uri, second) == {"S_orig": 1, "S_more": 1, "S_less": 1}

    calls.clear()  # a training setting is part of the training key: that candidate trains again
    retrain = tiny_config("name=refit", "runtime.task_runner=thread", "ope.fqe.n_steps=300",
                          "ope.fqe.learning_rate=1e-4", "candidates.0.train={n_steps: 300}")
    run_state_space_study(retrain, out, uri, art).result()
    assert calls == ["S_orig"]


def _cli(*args, cwd, **kw):
    return subprocess.Popen([sys.executable, "-m", "rlformulate.cli", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True, **kw)


def test_sigkill_mid_study_then_rerun_completes_without_retraining(tmp_path, shared_api):
    # FQE of seconds too: the kill comes while the candidate after the first finished is still being assessed
    sets = [a for s in TINY + ["name=crash", "runtime.max_workers=1", "train.n_steps=1500", "train.n_steps_per_epoch=500",
                               "ope.fqe.n_steps=1500", "ope.fqe.n_steps_per_epoch=500"]
            for a in ("--set", s)]
    proc = _cli("run", str(QUICK), *sets, cwd=tmp_path)
    uri = f"sqlite:///{tmp_path / 'outputs/mlflow.db'}"
    deadline = time.time() + 400
    first = None
    while time.time() < deadline and first is None:
        time.sleep(1)
        record = tmp_path / "outputs/crash/run.json"
        if not record.is_file():
            continue
        rec = json.loads(record.read_text())
        runs = MlflowClient(uri).search_runs(
            [rec["experiment_id"]], f"tags.mlflow.parentRunId = '{rec['parent_run_id']}' and attributes.status = 'FINISHED'")
        first = runs[0].data.tags["rlformulate.candidate"] if runs else None
    assert first, "no candidate finished in time"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert json.loads((tmp_path / "outputs/crash/run.json").read_text())["status"] == "running"

    rerun = _cli("rerun", str(tmp_path / "outputs/crash"), cwd=tmp_path)
    output, _ = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, output[-3000:]
    result = json.loads((tmp_path / "outputs/crash/result.json").read_text())
    assert result["mlflow"]["parent_run_id"] == rec["parent_run_id"]
    by = {c["name"]: c for c in result["candidates"]}
    assert by[first]["reused"] is True
    assert sum(c["reused"] for c in result["candidates"]) == 1
    assert finished_per_candidate(uri, result) == {"S_orig": 1, "S_more": 1, "S_less": 1}
    statuses = {s for _, s, _ in children(uri, result)}
    assert "RUNNING" not in statuses


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_signal_stops_promptly_and_marks_runs_killed(tmp_path, signum, shared_api):
    # a candidate that would train for minutes: the CLI must not wait for it
    sets = [a for s in TINY + ["name=intr", "runtime.max_workers=1", "train.n_steps=200000", "train.n_steps_per_epoch=500",
                               "train.compile=false"]
            for a in ("--set", s)]
    proc = _cli("run", str(QUICK), *sets, cwd=tmp_path)
    uri = f"sqlite:///{tmp_path / 'outputs/mlflow.db'}"
    deadline, running = time.time() + 400, []
    while time.time() < deadline and not running:
        time.sleep(1)
        record = tmp_path / "outputs/intr/run.json"
        if record.is_file():
            rec = json.loads(record.read_text())
            running = MlflowClient(uri).search_runs(
                [rec["experiment_id"]], f"tags.mlflow.parentRunId = '{rec['parent_run_id']}' and attributes.status = 'RUNNING'")
    assert running, "no candidate started in time"
    time.sleep(3)
    if signum == signal.SIGINT:
        os.killpg(proc.pid, signum)  # Ctrl-C in a terminal reaches the whole process group
    else:
        os.kill(proc.pid, signum)  # a scheduler or `kill` signals the main process only
    sent = time.time()
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, output[-3000:]
    assert time.time() - sent < 60, "waited for the running candidate"
    client = MlflowClient(uri)
    assert client.get_run(rec["parent_run_id"]).info.status == "KILLED"
    kids = client.search_runs([rec["experiment_id"]], f"tags.mlflow.parentRunId = '{rec['parent_run_id']}'")
    assert kids and {r.info.status for r in kids} <= {"KILLED", "FINISHED"}
    assert json.loads((tmp_path / "outputs/intr/run.json").read_text())["status"] == "interrupted"
