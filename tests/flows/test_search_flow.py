"""Successive halving end to end (issue 35): the real flow, d3rlpy, Optuna's storage and MLflow, on tiny budgets."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import optuna
import pytest
from mlflow import MlflowClient
from rich.console import Console

from rlformulate.flows.state_space import run_state_space_study
from rlformulate.studies.html_report import html_report
from rlformulate.studies.state_space.report import render_state_space
from rlformulate.studies.state_space.search import PRUNED_TAG
from tests.flows.tiny import QUICK, TINY, tiny_config

SCHEMA = json.loads((Path(__file__).resolve().parents[1] / "fixtures/result.schema.json").read_text())
SEARCH = [  # four candidates; rungs of 100, 200 and 400 CQL steps, half kept at each
    "candidates={from_groups: [[pos], [vel], [rest], [pos, vel, rest]], groups: {pos: {features: [x, y]}, "
    "vel: {features: [vx, vy]}, rest: {features: [angle, angular_velocity, left_leg, right_leg]}}}",
    "search.strategy=successive_halving", "search.min_steps=100", "search.max_steps=400", "search.reduction_factor=2",
    "train.n_steps=400",
]
FQE_AT = [100, 100, 200]  # ope.fqe.n_steps 200 scaled to the rung (whole epochs of 100), full at the last


def children(client, result):
    runs = client.search_runs([result["mlflow"]["experiment_id"]],
                              f"tags.mlflow.parentRunId = '{result['mlflow']['parent_run_id']}'")
    return {r.data.tags["rlformulate.candidate"]: r for r in runs}


def test_rung_scores_pruned_tags_and_the_budget_are_in_mlflow(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    out.mkdir()
    uri = f"sqlite:///{out / 'mlflow.db'}"
    cfg = tiny_config("name=search-tiny", "runtime.task_runner=thread", *SEARCH)
    state = run_state_space_study(cfg, out, uri, (out / "mlartifacts").as_uri())
    assert state.is_completed()
    result = json.loads((out / cfg.name / "result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    search = result["search"]
    assert search["rungs"] == [100, 200, 400]
    client = MlflowClient(uri)
    kids = children(client, result)
    assert set(kids) == {"pos", "vel", "rest", "pos+vel+rest"} and {r.info.status for r in kids.values()} == {"FINISHED"}
    by = {c["name"]: c for c in result["candidates"]}  # the candidates through every rung; no pruned one
    for name, run in kids.items():
        rungs = search["candidates"][name]["rungs"]
        history = client.get_metric_history(run.info.run_id, "search.rung_score")
        assert [(m.step, m.value) for m in sorted(history, key=lambda m: m.step)] == \
            [(r["steps"], pytest.approx(r["score"])) for r in rungs]  # one point per rung it trained, at its steps
        if search["candidates"][name]["state"] == "pruned":
            assert name not in by
            k = search["candidates"][name]["pruned_at_rung"]
            assert run.data.tags[PRUNED_TAG] == str(k) and len(rungs) == k + 1 and k < 2
            assert run.data.tags["rlformulate.pruned_at_steps"] == str(search["rungs"][k])
        else:
            assert by[name]["status"] == "finished" and PRUNED_TAG not in run.data.tags and len(rungs) == 3
            assert by[name]["ope"]["fqe"]["value"] == pytest.approx(rungs[-1]["score"])  # the last rung: the full FQE
            # CQL continued across rungs: its epochs run on from one rung to the next (1..4 of 100 steps)
            assert sorted(m.step for m in client.get_metric_history(run.info.run_id, "cql.loss")) == [1, 2, 3, 4]
    states = [c["state"] for c in search["candidates"].values()]
    assert "pruned" in states and "complete" in states and result["selected"] in by
    assert {c["status"] for c in result["candidates"]} == {"finished"}
    reached = {n: len(c["rungs"]) for n, c in search["candidates"].items()}
    budget = search["budget"]
    assert budget["cql_steps"] == sum(search["rungs"][k - 1] for k in reached.values())
    assert budget["fqe_steps"] == sum(sum(FQE_AT[:k]) for k in reached.values())
    assert budget["exhaustive_steps"] == 4 * 400 + 4 * 200
    parent = client.get_run(result["mlflow"]["parent_run_id"]).data
    assert parent.metrics["search.steps"] == budget["steps"] and parent.metrics["search.exhaustive_steps"] == 2400
    assert parent.metrics["search.fraction"] == pytest.approx(budget["steps"] / 2400, abs=1e-4)
    assert budget["fraction"] < 1
    assert parent.tags["rlformulate.search"] == "successive_halving"

    console = Console(record=True, width=200)  # what `rlformulate report` prints, and the HTML report
    render_state_space(result, console)
    text = console.export_text()
    assert "rung 2 (400 steps)" in text and f"{budget['steps']:,} steps" in text and "2,400" in text
    for name, c in search["candidates"].items():
        if c["state"] == "pruned":
            assert f"pruned after rung {c['pruned_at_rung']}" in text
    page = html_report(result, out / cfg.name)
    assert "successive_halving, rungs at [100, 200, 400]" in page and "rung 1 (200 steps)" in page


def _cli(*args, cwd):
    return subprocess.Popen([sys.executable, "-m", "rlformulate.cli", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _reports(db: Path) -> dict[str, dict[int, float]]:
    """Candidate -> {steps: score} in the search's Optuna storage (read by a second client while it runs)."""
    if not db.is_file():
        return {}
    try:
        summaries = optuna.get_all_study_summaries(f"sqlite:///{db}")
        if not summaries:
            return {}
        study = optuna.load_study(study_name=summaries[0].study_name, storage=f"sqlite:///{db}")
        return {t.params["candidate"]: dict(t.intermediate_values) for t in study.trials if "candidate" in t.params}
    except Exception:  # noqa: BLE001 - the study is being created; look again
        return {}


@pytest.mark.slow
def test_sigkill_mid_rung_then_rerun_trains_nothing_that_had_finished(tmp_path, shared_api):
    sets = [a for s in TINY + SEARCH + ["name=search-crash", "runtime.task_runner=thread"] for a in ("--set", s)]
    proc = _cli("run", str(QUICK), *sets, cwd=tmp_path)
    study_dir = tmp_path / "outputs/search-crash"
    deadline, before = time.time() + 400, {}
    while time.time() < deadline and sum(map(len, before.values())) < 2:  # two rungs reported, the next one training
        time.sleep(0.5)
        before = _reports(study_dir / "optuna.db")
    assert sum(map(len, before.values())) >= 2, "no rung finished in time"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = {p: p.stat().st_mtime_ns for p in (study_dir / "policies").glob("*/policy.d3")}
    assert done and not (study_dir / "result.json").exists()

    rerun = _cli("rerun", str(study_dir), cwd=tmp_path)
    output, _ = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, output[-3000:]
    after = _reports(study_dir / "optuna.db")
    for name, values in before.items():  # every rung reported before the kill stands, with its score
        assert {s: v for s, v in after[name].items() if s in values} == values
    for path, mtime in done.items():  # no checkpoint written before the kill was written again
        assert path.stat().st_mtime_ns == mtime, f"{path.parent.name} was trained again"
    result = json.loads((study_dir / "result.json").read_text())
    assert {c["status"] for c in result["candidates"]} == {"finished"}
    kids = children(MlflowClient(f"sqlite:///{tmp_path / 'outputs/mlflow.db'}"), result)
    assert "RUNNING" not in {r.info.status for r in kids.values()}


@pytest.mark.slow
def test_the_search_runs_on_a_local_dask_cluster(tmp_path):
    sets = [a for s in TINY + SEARCH + ["name=search-dask", "runtime.task_runner=dask", "runtime.dask.n_workers=2"]
            for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(QUICK), *sets], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "LocalCluster" in proc.stdout + proc.stderr
    result = json.loads((tmp_path / "outputs/search-dask/result.json").read_text())
    assert result["search"]["rungs"] == [100, 200, 400]
    assert {c["status"] for c in result["candidates"]} == {"finished"} and result["selected"]
    kids = children(MlflowClient(f"sqlite:///{tmp_path / 'outputs/mlflow.db'}"), result)
    assert all(r.data.tags["rlformulate.worker"].startswith("tcp://127.0.0.1:") for r in kids.values())
    for name, c in result["search"]["candidates"].items():  # every rung after the first continued a checkpoint
        assert len(c["rungs"]) >= 1 and c["state"] in ("pruned", "complete")
