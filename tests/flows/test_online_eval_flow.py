"""End to end: the online study's real Prefect flow, real d3rlpy fine-tuning, a real MLflow store with a champion.

The champion is built here: CQL on a tiny MATB data set, registered as ``tiny-champion-policy@champion``
in the test's own store (what ``configs/matb/state_space.quick.yaml`` does at CI size).
"""

import json
from pathlib import Path

import jsonschema
import pandas as pd
import pytest
from mlflow import MlflowClient

from rlformulate import load_config, tracking
from rlformulate.collect.matb import collect_matb
from rlformulate.config.collect import MATBCollectConfig
from rlformulate.config.sections import CandidateConfig, CQLConfig, DatasetConfig
from rlformulate.data.sources import open_dataset
from rlformulate.formulation.rewards import build_reward
from rlformulate.formulation.spaces import build_space
from rlformulate.policies.references import resolve_reference
from rlformulate.policies.trained import train_cql_policy
from rlformulate.studies.online_eval import plan_sessions, run_session

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = json.loads((ROOT / "tests/fixtures/result.schema.json").read_text())
QUICK = ROOT / "configs/matb/online_eval.quick.yaml"
COLLECT = {"env": "rlformulate/MATB-v0", "participants": 2, "block_s": 20.0}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def champion(tmp_path_factory):
    """(output dir, tracking URI, artifact root) of a store holding ``tiny-champion-policy@champion``."""
    out = tmp_path_factory.mktemp("online") / "outputs"
    out.mkdir()
    uri, artifacts = f"sqlite:///{out / 'mlflow.db'}", (out / "mlartifacts").as_uri()
    dataset = open_dataset(DatasetConfig(source="matb", collect=COLLECT),
                           collect_matb(MATBCollectConfig(**COLLECT), out / "champion-data", show_progress=False))
    cand = CandidateConfig(name="S_task+wl", groups=["task", "wl"])
    space = build_space(cand, dataset.schema.features, 0)
    handle = train_cql_policy("tiny", dataset, space, cand, build_reward(load_config(QUICK).reward,
                              dataset.schema.reward_components),
                              CQLConfig(n_steps=100, n_steps_per_epoch=100, hidden_units=[32, 32], batch_size=32),
                              1.0, 0.99, 0, out / "champion", "tiny")
    exp = tracking.get_or_create_experiment(uri, "tiny-champion", artifacts)
    run = tracking.start_run(uri, exp, run_name="tiny-champion", tags={})
    tracking.register_policy(uri, run, Path(handle.path).parent, "tiny-champion-policy")
    tracking.end_run(uri, run)
    return out, uri, artifacts


def tiny(*extra):
    return load_config(QUICK, [
        "name=tiny-online-eval", "dataset.collect.participants=2", "dataset.collect.block_s=20",
        "participants.n=2", "session.block_s=20", "agents.rl=models:/tiny-champion-policy@champion",
        "agents.finetune.n_steps=50", "agents.finetune.n_steps_per_epoch=50", "runtime.show_progress=false",
        "runtime.task_runner=thread",
        *extra])


def test_online_flow_writes_the_table_the_analysis_and_one_child_run_per_session(champion, prefect_api, tmp_path,
                                                                                  monkeypatch):
    from rlformulate.flows.online_eval import run_online_eval_study

    monkeypatch.chdir(tmp_path)
    out, uri, artifacts = champion
    cfg = tiny()
    state = run_online_eval_study(cfg, out, uri, artifacts)
    assert state.is_completed()
    result = json.loads((out / cfg.name / "result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    sessions = plan_sessions(cfg)
    assert [c["name"] for c in result["candidates"]] == [s.name for s in sessions]
    assert [c["status"] for c in result["candidates"]] == ["finished"] * 4
    assert sorted(c["agent"] for c in result["candidates"]) == ["RB", "RB", "RL", "RLFT"]
    assert all(c["steps"] == 28 for c in result["candidates"])  # 7 blocks of 4 decisions
    rlft = next(c for c in result["candidates"] if c["agent"] == "RLFT")
    assert [f["block"] for f in rlft["finetune"]] == [1, 2, 3, 4, 5, 6]  # after every block but the last
    assert [f["session_transitions"] for f in rlft["finetune"]] == [4, 8, 12, 16, 20, 24]
    assert result["rl"]["reference"] == "models:/tiny-champion-policy@champion"
    assert result["rl"]["features"][-1] == "wl_overall"

    table = pd.read_csv(result["table"]["csv"])
    assert len(table) == 4 * 4 * 11 == result["table"]["rows"]  # sessions x (UL, NL, OL, overall) x metrics
    assert table.equals(pd.read_parquet(result["table"]["parquet"]))
    assert table.loc[(table["metric"] == "comms_response_s") & (table["condition"] == "UL"), "value"].isna().all()
    rb = table[(table["agent"] == "RB") & (table["metric"] == "tracking_rmse_px") & (table["condition"] == "overall")]
    cell = next(r for r in result["summary"] if (r["metric"], r["agent"], r["condition"]) ==
                ("tracking_rmse_px", "RB", "overall"))
    assert cell["n"] == 2 and cell["mean"] == pytest.approx(rb["value"].mean())
    assert cell["sd"] == pytest.approx(rb["value"].std(ddof=1))
    assert {(t["agent_a"], t["agent_b"]) for t in result["tests"]} == {("RB", "RL"), ("RB", "RLFT"), ("RL", "RLFT")}

    client = MlflowClient(uri)
    parent = client.get_run(result["mlflow"]["parent_run_id"])
    assert parent.info.status == "FINISHED"
    children = client.search_runs([result["mlflow"]["experiment_id"]],
                                  f"tags.mlflow.parentRunId = '{parent.info.run_id}'")
    assert sorted(r.info.run_name for r in children) == sorted(f"{cfg.name}/{s.name}/0" for s in sessions)
    by_name = {r.data.tags["rlformulate.candidate"]: r for r in children}
    assert by_name[rlft["name"]].data.params["agent"] == "RLFT"
    assert len(client.get_metric_history(by_name[rlft["name"]].info.run_id, "rlft.loss")) == 6
    for c in result["candidates"]:
        assert by_name[c["name"]].data.metrics["return"] == pytest.approx(c["return"])
    artifacts_of_parent = {a.path for a in client.list_artifacts(parent.info.run_id)}
    assert {"table.csv", "table.parquet", "summary.csv", "tests.csv", "plots", "result.json"} <= artifacts_of_parent
    assert len(client.list_artifacts(parent.info.run_id, "plots")) == 11
    assert parent.data.metrics["tracking_rmse_px.RB.overall"] == pytest.approx(cell["mean"])
    assert "mean (sd) over participants" in parent.data.tags["mlflow.note.content"]

    # the same seed gives the same table: each session again, in this process, without Prefect
    dataset = open_dataset(cfg.dataset, Path(result["dataset"]["path"]))
    policy = resolve_reference(cfg.agents.rl, dataset, uri, tmp_path / "ref").to_dict()
    again = pd.DataFrame([r for s in sessions for r in run_session(cfg, s, dataset, policy, tmp_path)["rows"]])
    pd.testing.assert_frame_equal(again.reset_index(drop=True), table, check_dtype=False)

    # run again: every session is reused by its key (nothing is simulated or fine-tuned again), the table is the same
    state = run_online_eval_study(cfg, out, uri, artifacts)
    assert state.is_completed()
    rerun = json.loads((out / cfg.name / "result.json").read_text())
    assert rerun["mlflow"]["parent_run_id"] != result["mlflow"]["parent_run_id"]
    assert [c["reused"] for c in rerun["candidates"]] == [True] * 4
    pd.testing.assert_frame_equal(pd.read_csv(rerun["table"]["csv"]), table)
    children = client.search_runs([rerun["mlflow"]["experiment_id"]],
                                  f"tags.mlflow.parentRunId = '{rerun['mlflow']['parent_run_id']}'")
    assert len(children) == 4  # the reused sessions' runs are copied under the new parent
