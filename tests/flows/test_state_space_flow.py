"""End to end: the real Prefect flow, real d3rlpy training, a real MLflow SQLite store."""

import json
from pathlib import Path

import jsonschema
import pytest
from mlflow import MlflowClient

from rlformulate.flows.state_space import run_state_space_study
from tests.flows.tiny import tiny_config

SCHEMA = json.loads((Path(__file__).resolve().parents[1] / "fixtures/result.schema.json").read_text())  # the repo's copy

pytestmark = pytest.mark.slow


@pytest.fixture
def study(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    uri = f"sqlite:///{out / 'mlflow.db'}"
    out.mkdir()
    return out, uri, (out / "mlartifacts").as_uri()


def test_flow_writes_result_mlflow_runs_and_champion(study, tmp_path):
    out, uri, artifacts = study
    cfg = tiny_config()
    state = run_state_space_study(cfg, out, uri, artifacts)
    assert state.is_completed()
    result = json.loads((out / cfg.name / "result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    assert [c["status"] for c in result["candidates"]] == ["finished"] * 3
    assert sorted(result["ranking"]) == ["S_less", "S_more", "S_orig"]
    assert result["selected"] == result["ranking"][0]
    by_name = {c["name"]: c for c in result["candidates"]}
    assert by_name["S_more"]["features"][-2:] == ["noise_0", "noise_1"]
    assert by_name["S_less"]["features"][:2] == ["vx", "vy"]
    assert result["union_features"] == ["x", "y", "vx", "vy", "angle", "angular_velocity", "left_leg",
                                        "right_leg", "noise_0", "noise_1"]
    # ranking follows the estimates
    values = [by_name[n]["ope"]["fqe"]["value"] for n in result["ranking"]]
    assert values == sorted(values, reverse=True)
    for c in result["candidates"]:
        fqe = c["ope"]["fqe"]
        assert fqe["ci_low"] <= fqe["value"] <= fqe["ci_high"]
        assert c["ground_truth"]["episodes"] == 3
    assert result["selection_matches_ground_truth"] == (result["selected"] == result["ground_truth_selected"])
    # P(best) from paired replicates, for every candidate; result.json keeps the probabilities, not the replicates
    p_best = {n: by_name[n]["ope"]["fqe"]["p_best"] for n in by_name}
    assert sum(p_best.values()) == pytest.approx(1.0) and all(0 <= p <= 1 for p in p_best.values())
    assert result["p_best_replicates"] == cfg.ope.bootstrap.p_best_replicates == 1000
    assert not any("fqe_replicates" in c for c in result["candidates"])

    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(cfg.name)
    assert exp.experiment_id == result["mlflow"]["experiment_id"]
    parent = client.get_run(result["mlflow"]["parent_run_id"])
    assert parent.info.status == "FINISHED"
    assert parent.data.tags["rlformulate.selected"] == result["selected"]
    children = client.search_runs(
        [exp.experiment_id], f"tags.mlflow.parentRunId = '{parent.info.run_id}' and attributes.status = 'FINISHED'"
    )
    assert sorted(r.data.tags["rlformulate.candidate"] for r in children) == ["S_less", "S_more", "S_orig"]
    for r in children:
        name = r.data.tags["rlformulate.candidate"]
        assert r.data.metrics["ope.fqe.value"] == pytest.approx(by_name[name]["ope"]["fqe"]["value"])
        assert r.data.metrics["ope.p_best"] == pytest.approx(p_best[name])  # logged at the fan-in
        assert r.data.metrics["gt.discounted_mean"] == pytest.approx(by_name[name]["ground_truth"]["discounted_mean"])
        assert [m.step for m in client.get_metric_history(r.info.run_id, "cql.loss")] == [1, 2]
        assert len(client.get_metric_history(r.info.run_id, "fqe.initial_value")) == 2
        assert r.info.run_name == f"{cfg.name}/{name}/0"
    champion = client.get_model_version_by_alias(f"{cfg.name}-policy", "champion")
    winner_run = by_name[result["selected"]]["mlflow_run_id"]
    assert champion.run_id == winner_run  # the winner's own run, not any registered model
    assert client.get_model_version_by_alias(f"{cfg.name}-policy", "best-trained").version == champion.version
    assert result["best_trained"] == {**result["champion"], "alias": "best-trained", "candidate": result["selected"]}
    assert not (tmp_path / "d3rlpy_logs").exists()

    # two tasks per candidate: CQL, then FQE and rollouts of what it trained, which start once it ends
    from prefect import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    with get_client(sync_client=True) as prefect:
        runs = prefect.read_task_runs(flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[result["prefect"]["flow_run_id"]])))
    by_task = {r.name: r for r in runs}
    for name in ("S_orig", "S_more", "S_less"):
        train, assess = by_task[f"train-{name}"], by_task[f"assess-{name}"]
        assert train.state.is_completed() and assess.state.is_completed()
        assert assess.start_time >= train.end_time
    assert not (tmp_path / "mlruns").exists()

    # the registered champion is a usable pyfunc policy over named feature columns
    import mlflow
    import pandas as pd

    # resolved through the client: no process-global tracking URI leaks into other tests
    model = mlflow.pyfunc.load_model(client.get_model_version_download_uri(f"{cfg.name}-policy", champion.version))
    frame = pd.read_parquet(result["dataset"]["path"]).head(5)
    if result["selected"] == "S_more":
        frame["noise_0"] = frame["noise_1"] = 0.0
    assert model.predict(frame).shape == (5,)

    # the same collect config reuses the stored dataset: not collected again
    mtime = Path(result["dataset"]["path"]).stat().st_mtime_ns
    state2 = run_state_space_study(tiny_config("name=tiny-again", "train.n_steps=100"), out, uri, artifacts)
    assert state2.is_completed()
    again = json.loads((out / "tiny-again" / "result.json").read_text())
    assert again["dataset"] == result["dataset"]
    assert Path(result["dataset"]["path"]).stat().st_mtime_ns == mtime


def test_fqe_settings_chosen_per_candidate_and_a_batched_ensemble_reach_mlflow_and_result(study):
    """ope.fqe.select: every grid setting's score and the chosen one in each child run and in result.json."""
    out, uri, artifacts = study
    cfg = tiny_config("name=tiny-select", "ope.fqe.ensemble=2", "ope.fqe.select={holdout: 0.25, grid: ["
                      "{name: fast, learning_rate: 1.0e-3}, {name: slow, learning_rate: 1.0e-4, n_steps: 100}]}")
    assert cfg.ope.fqe.ensemble_mode == "batched"
    state = run_state_space_study(cfg, out, uri, artifacts)
    assert state.is_completed()
    result = json.loads((out / cfg.name / "result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(cfg.name)
    children = {r.data.tags["rlformulate.candidate"]: r for r in client.search_runs(
        [exp.experiment_id], f"tags.mlflow.parentRunId = '{result['mlflow']['parent_run_id']}'")}
    for c in result["candidates"]:
        sel = c["fqe_select"]
        assert set(sel["scores"]) == {"fast", "slow"} and sel["chosen"] == min(sel["scores"], key=sel["scores"].get)
        assert sel["settings"]["slow"] == {"learning_rate": 1e-4, "n_steps": 100}
        run = children[c["name"]]
        assert run.data.params["fqe.select.chosen"] == sel["chosen"]
        for name, score in sel["scores"].items():
            assert run.data.metrics[f"fqe.select.{name}.score"] == pytest.approx(score)
        fqe = c["ope"]["fqe"]
        assert fqe["ci_low"] < fqe["value"] < fqe["ci_high"]  # two fits: their spread joins the interval
