"""End to end: the OPE-quality study's Prefect flow, real CQL, FQE, estimators, rollouts and MLflow store."""

import json
import math
from pathlib import Path

import jsonschema
import pytest
from mlflow import MlflowClient
from rich.console import Console

from rlformulate import load_config
from rlformulate.flows.ope_quality import run_ope_quality_study
from rlformulate.studies import render
from tests.flows.tiny import TINY

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = json.loads((ROOT / "tests/fixtures/result.schema.json").read_text())  # the repo's copy, always there
QUICK = ROOT / "configs/lunarlander/ope_quality.quick.yaml"
ESTIMATORS = ["dm", "is", "pdis", "wis", "wpdis", "dr", "wdr"]
POLICIES = (
    "policies=[{name: random, reference: random}, {name: ddqn_best, reference: 'checkpoint:ddqn_best'}, "
    "{name: cql_small, train: {data_fraction: 0.5, n_steps: 100, n_steps_per_epoch: 100}}, {name: cql_full, train: {}}, "
    "{name: broken, reference: 'study:/nonexistent/S_orig'}]"
)
FINISHED = ["random", "ddqn_best", "cql_small", "cql_full"]

pytestmark = pytest.mark.slow


@pytest.fixture
def study(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    out.mkdir()
    return out, f"sqlite:///{out / 'mlflow.db'}", (out / "mlartifacts").as_uri()


def test_ope_quality_flow_scores_every_estimator_against_ground_truth(study):
    out, uri, artifacts = study
    cfg = load_config(QUICK, TINY + ["name=tiny-ope-quality", POLICIES, "runtime.task_runner=thread"])
    state = run_ope_quality_study(cfg, out, uri, artifacts)
    assert state.is_completed()
    result = json.loads((out / cfg.name / "result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    assert result["kind"] == "ope_quality" and result["selection_rule"] == "argmax:dm"
    by = {c["name"]: c for c in result["candidates"]}
    assert list(by) == FINISHED + ["broken"]
    assert [by[n]["status"] for n in FINISHED] == ["finished"] * 4
    assert by["broken"]["status"] == "failed" and "does not exist" in by["broken"]["error"]  # isolated
    assert result["behavior"]["source"] == "logged" and result["behavior"]["column"] == "behavior_prob"
    n_episodes = result["dataset"]["n_episodes"]
    for name in FINISHED:
        c = by[name]
        assert list(c["ope"]) == ESTIMATORS and c["ope_errors"] == {}
        for est, d in c["ope"].items():
            assert math.isfinite(d["value"]) and d["ci_low"] <= d["ci_high"], (est, d)
            if est in ("wis", "wpdis", "wdr"):  # a ratio: its point may sit just outside the bootstrap's percentiles
                width = d["ci_high"] - d["ci_low"]
                assert d["ci_low"] - width <= d["value"] <= d["ci_high"] + width, (est, d)
            else:
                assert d["ci_low"] <= d["value"] <= d["ci_high"], (est, d)
            assert ("ess" in d) == (est != "dm")
            if est != "dm":
                assert 1.0 - 1e-9 <= d["ess"] <= n_episodes + 1e-9
        assert c["ground_truth"]["episodes"] == 3
    assert by["cql_small"]["policy"]["source"]["data_fraction"] == 0.5
    assert by["cql_small"]["policy"]["source"]["episodes"] == n_episodes // 2
    assert by["ddqn_best"]["policy"]["path"].endswith("policies/ddqn_best.d3")
    # uniform target on logged data: the random episodes (logged with mu = 1/4) keep weight 1, the rest decay
    assert by["random"]["ope"]["is"]["max_weight"] == pytest.approx(1.0)

    # quality: over the 4 finished policies, against the discounted truth of the policy each estimator
    # estimates (dm: the greedy policy's rollouts; the IS family: the epsilon-soft policy's), exactly as defined
    for est in ESTIMATORS:
        key = "ground_truth" if est == "dm" else "ground_truth_soft"
        truth = {n: by[n][key]["discounted_mean"] for n in FINISHED}
        assert result["quality_against"][est] == f"{key}.discounted_mean"
        q = result["quality"][est]
        values = {n: by[n]["ope"][est]["value"] for n in FINISHED}
        pick = max(FINISHED, key=lambda n: values[n])
        assert q["n_policies"] == 4 and q["top_pick"] == pick
        assert q["regret_at_1"] == pytest.approx(max(truth.values()) - truth[pick])
        assert q["mean_abs_error"] == pytest.approx(sum(abs(values[n] - truth[n]) for n in FINISHED) / 4)
        span = max(truth.values()) - min(truth.values())
        assert q["normalized_regret_at_1"] == pytest.approx((max(truth.values()) - truth[pick]) / span)
        held = sum(by[n]["ope"][est]["ci_low"] <= truth[n] <= by[n]["ope"][est]["ci_high"] for n in FINISHED)
        assert q["n_covered"] == held and q["coverage"] == pytest.approx(held / 4)
    assert result["ranking"] == sorted(FINISHED, key=lambda n: -by[n]["ope"]["dm"]["value"])
    assert result["selected"] == result["ranking"][0]

    client = MlflowClient(uri)
    parent = client.get_run(result["mlflow"]["parent_run_id"])
    assert parent.info.status == "FAILED"  # one policy failed
    assert parent.data.tags["rlformulate.kind"] == "ope_quality"
    assert parent.data.tags["rlformulate.failed_candidates"] == "broken"
    assert parent.data.metrics["quality.dm.mean_abs_error"] == pytest.approx(result["quality"]["dm"]["mean_abs_error"])
    assert parent.data.metrics["quality.dm.coverage"] == pytest.approx(result["quality"]["dm"]["coverage"])
    assert parent.data.metrics["quality.dm.normalized_regret_at_1"] == pytest.approx(
        result["quality"]["dm"]["normalized_regret_at_1"])
    assert {"quality.json", "ope_table.csv", "ope_quality.txt", "result.json", "estimates_vs_truth.png",
            "training_curves.png"} <= {a.path for a in client.list_artifacts(parent.info.run_id)}
    assert "ope_quality" in parent.data.tags["mlflow.note.content"]  # the tables, as the run's description
    children = client.search_runs([result["mlflow"]["experiment_id"]], f"tags.mlflow.parentRunId = '{parent.info.run_id}'")
    assert sorted(r.data.tags["rlformulate.candidate"] for r in children) == sorted(FINISHED + ["broken"])
    for r in children:
        name = r.data.tags["rlformulate.candidate"]
        if name == "broken":
            assert r.info.status == "FAILED"
            continue
        assert r.info.status == "FINISHED" and r.info.run_id == by[name]["mlflow_run_id"]
        for est in ESTIMATORS:
            for k in ("value", "ci_low", "ci_high") + (("ess",) if est != "dm" else ()):
                assert r.data.metrics[f"ope.{est}.{k}"] == pytest.approx(by[name]["ope"][est][k])
        assert r.data.metrics["gt.discounted_mean"] == pytest.approx(by[name]["ground_truth"]["discounted_mean"])
        assert r.data.metrics["gt.return_mean"] == pytest.approx(by[name]["ground_truth"]["return_mean"])

    console = Console(record=True, width=220)
    render(result, console)
    text = console.export_text()
    for row in ("GT discounted", "GT undiscounted (sd)", "dm (FQE)", "wdr", "ESS, IS family",
                "Spearman", "regret@1", "norm. regret@1", "CI coverage", "selected: "):
        assert row in text

    # the same config again resumes the incomplete execution: finished policies are reused under the same
    # parent run, only the broken one is tried (and fails) again
    again = run_ope_quality_study(cfg, out, uri, artifacts).result()
    assert [c["reused"] for c in again["candidates"]] == [True] * 4 + [False]
    assert [c["mlflow_run_id"] for c in again["candidates"][:4]] == [by[n]["mlflow_run_id"] for n in FINISHED]
    assert again["quality"] == result["quality"]
    assert again["mlflow"]["parent_run_id"] == parent.info.run_id
