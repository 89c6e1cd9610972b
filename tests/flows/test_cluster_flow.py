"""End to end on MATB data: a state-space study whose FQE resamples participants and reads the step.

Real Prefect flow (ephemeral API), real d3rlpy, a real MLflow store; a tiny MATB data set of three
participants. With ``ope.bootstrap.cluster: participant`` the P(best) replicates are drawn over the three
participants' means, not the initial states, and FQE's inputs (``standardize``, ``time_feature``) reach
every candidate while the policies still act on their own spaces.
"""

import json
from pathlib import Path

import jsonschema
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = json.loads((ROOT / "tests/fixtures/result.schema.json").read_text())

pytestmark = pytest.mark.slow


def tiny_matb(**ope):
    from rlformulate.studies import parse_config

    raw = yaml.safe_load((ROOT / "configs/matb/state_space.quick.yaml").read_text())
    raw["name"] = "tiny-matb-cluster"
    raw["dataset"]["collect"].update(participants=3, sessions_per_participant=2, block_s=20.0)
    raw["candidates"] = [{"name": "S_task", "groups": ["task"]}, {"name": "random", "policy": "random"}]
    raw["train"].update(n_steps=100, n_steps_per_epoch=100, hidden_units=[32, 32], batch_size=32)
    raw["ope"] = {"fqe": {"n_steps": 100, "n_steps_per_epoch": 50, "hidden_units": [32, 32], "batch_size": 32,
                          "ensemble": 2, **ope.pop("fqe", {})}, **ope}
    raw["ground_truth"].update(episodes=2, n_envs=2)
    raw["runtime"] = {"task_runner": "thread", "show_progress": False}
    return parse_config(raw, "tiny MATB config")


def test_a_study_with_participant_clusters_and_the_step(tmp_path, monkeypatch, prefect_api):
    from rlformulate.flows.state_space import run_state_space_study
    from rlformulate.studies.state_space.evaluate import assess_candidate

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    out.mkdir()
    cfg = tiny_matb(bootstrap={"cluster": "participant"}, fqe={"standardize": True, "time_feature": True})
    state = run_state_space_study(cfg, out, f"sqlite:///{out / 'mlflow.db'}", (out / "mlartifacts").as_uri())
    assert state.is_completed()
    result = json.loads((out / cfg.name / "result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    assert [c["status"] for c in result["candidates"]] == ["finished", "finished"]
    assert result["config"]["ope"]["bootstrap"]["cluster"] == "participant"
    for c in result["candidates"]:
        fqe = c["ope"]["fqe"]
        assert fqe["ci_low"] < fqe["value"] < fqe["ci_high"]
    assert sum(c["ope"]["fqe"]["p_best"] for c in result["candidates"]) == pytest.approx(1.0)

    # the replicates behind P(best) resample the 3 participants (6 sessions, so 6 initial states otherwise)
    from rlformulate.data import sources

    dataset = sources.open_dataset(cfg.dataset, next((out / "datasets").glob("*/dataset.parquet")))
    s_task = next(c for c in result["candidates"] if c["name"] == "S_task")
    entry = assess_candidate(cfg.model_copy(update={"ground_truth": cfg.ground_truth.model_copy(
        update={"enabled": False})}), "S_task", dataset, {"policy_dir": s_task["policy_dir"]})
    assert entry["fqe_replicates"]["n_initial_states"] == 3 and entry["fqe_replicates"]["n_fits"] == 2
    assert entry["ope"]["fqe"]["value"] == pytest.approx(s_task["ope"]["fqe"]["value"], rel=1e-5)
