"""End to end: the reward study's Prefect flow, real d3rlpy training and FQE, a real MLflow SQLite store."""

import json
import math
from pathlib import Path

import jsonschema
import pytest
from mlflow import MlflowClient
from rich.console import Console

from rlformulate import load_config
from rlformulate.flows.reward import run_reward_study
from rlformulate.studies import render
from tests.flows.tiny import TINY

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = json.loads((ROOT / "tests/fixtures/result.schema.json").read_text())  # the repo's copy, always there
REWARD_QUICK = ROOT / "configs/lunarlander/reward.quick.yaml"
NAMES = ["f", "f_r1", "f_r2", "f_r3"]

pytestmark = pytest.mark.slow


def tiny_reward_config(*extra):
    """The quick reward config on the tiny state-space dataset and budgets (tests/flows/tiny.py)."""
    return load_config(REWARD_QUICK, TINY + ["name=tiny-reward", "bad=random", "validation.train={}",
                                             "runtime.task_runner=thread", *extra])


@pytest.fixture
def study(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    out.mkdir()
    return out, f"sqlite:///{out / 'mlflow.db'}", (out / "mlartifacts").as_uri()


def test_reward_flow_writes_separation_results_runs_and_winner(study):
    out, uri, artifacts = study
    cfg = tiny_reward_config()
    state = run_reward_study(cfg, out, uri, artifacts)
    assert state.is_completed()
    result = json.loads((out / cfg.name / "result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    assert result["kind"] == "reward" and result["selection_rule"] == "argmax:mean_difference"
    assert [c["name"] for c in result["candidates"]] == NAMES
    assert [c["status"] for c in result["candidates"]] == ["finished"] * 4
    by = {c["name"]: c for c in result["candidates"]}
    diffs = [by[n]["separation"]["mean_difference"] for n in result["ranking"]]
    assert sorted(result["ranking"]) == NAMES and diffs == sorted(diffs, reverse=True)
    assert result["selected"] == result["ranking"][0]
    n0 = result["dataset"]["n_episodes"]
    for c in result["candidates"]:
        s = c["separation"]
        assert s["n_good"] == s["n_bad"] == n0  # both policies valued at every initial state
        assert s["mean_difference"] == pytest.approx(s["mean_good"] - s["mean_bad"])
        assert s["mean_good"] * n0 + s["mean_bad"] * n0 == pytest.approx(0.0, abs=1e-9)  # pooled: centred together
        assert s["mean_difference_ci_low"] <= s["mean_difference"] <= s["mean_difference_ci_high"]
        assert 0.0 <= s["js"] <= math.log(2) and s["kl"] >= 0.0
        raw = c["ope"]["fqe_good"]["value"] - c["ope"]["fqe_bad"]["value"]
        assert s["mean_difference"] == pytest.approx(raw / s["pooled_sd"])
        assert c["ground_truth"]["episodes"] == 3 and Path(c["plot"]).is_file()

    # the policies: CQL trained here (S_orig, reward f) and the uniform random policy; both rolled out
    good, bad = result["policies"]["good"], result["policies"]["bad"]
    assert good["handle"]["kind"] == "train" and good["handle"]["source"]["reward"] == "f"
    assert good["handle"]["features"] == result["state"]["features"] == ["x", "y", "vx", "vy", "angle",
                                                                        "angular_velocity", "left_leg", "right_leg"]
    assert bad["handle"]["kind"] == "random" and bad["handle"]["path"] is None
    assert good["ground_truth"]["episodes"] == bad["ground_truth"]["episodes"] == 3
    val = result["validation"]
    assert sorted(val["ranking"]) == NAMES
    assert val["selected_yields_best_policy"] == (result["selected"] == val["best"])

    client = MlflowClient(uri)
    parent = client.get_run(result["mlflow"]["parent_run_id"])
    assert parent.info.status == "FINISHED"
    assert parent.data.tags["rlformulate.selected"] == result["selected"]
    assert parent.data.tags["rlformulate.kind"] == "reward"
    assert {"separation", "training_curves.png", "result.json"} <= {a.path for a in client.list_artifacts(parent.info.run_id)}
    assert len(client.list_artifacts(parent.info.run_id, "separation")) == len(result["ranking"])
    children = client.search_runs([result["mlflow"]["experiment_id"]],
                                  f"tags.mlflow.parentRunId = '{parent.info.run_id}'")
    assert sorted(r.data.tags["rlformulate.candidate"] for r in children) == NAMES
    for r in children:
        name = r.data.tags["rlformulate.candidate"]
        assert r.info.status == "FINISHED" and r.info.run_id == by[name]["mlflow_run_id"]
        for key in ("mean_good", "mean_bad", "mean_difference", "js", "kl", "cohens_d",
                    "mean_difference_ci_low", "mean_difference_ci_high"):
            assert r.data.metrics[f"sep.{key}"] == pytest.approx(by[name]["separation"][key])
        assert r.data.metrics["gt.return_mean"] == pytest.approx(by[name]["ground_truth"]["return_mean"])
        assert len(client.get_metric_history(r.info.run_id, "fqe_good.initial_value")) == 2
        assert f"{name}.png" in [a.path for a in client.list_artifacts(r.info.run_id)]
    champion = client.get_model_version_by_alias(f"{cfg.name}-policy", "champion")
    assert champion.run_id == by[result["selected"]]["mlflow_run_id"]

    console = Console(record=True, width=200)
    render(result, console)
    text = console.export_text()
    for row in ("mean worst (π−)", "mean best (π+)", "mean difference", "JS divergence", "KL divergence"):
        assert row in text
    assert f"selected: {result['selected']}" in text and f"{result['selected']} *" in text

    # the same config again: the trained policy and every candidate are reused, under a new parent run
    trained = Path(good["handle"]["path"])
    mtime = trained.stat().st_mtime_ns
    again = run_reward_study(cfg, out, uri, artifacts).result()
    assert [c["reused"] for c in again["candidates"]] == [True] * 4
    assert trained.stat().st_mtime_ns == mtime
    assert again["ranking"] == result["ranking"] and again["mlflow"]["parent_run_id"] != parent.info.run_id
