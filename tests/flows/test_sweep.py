"""``rlformulate sweep``: one study per seed under a sweep run; sweep.json; a failed seed reruns alone."""

import json

import pytest
from mlflow import MlflowClient

import rlformulate.studies.state_space.evaluate
from rlformulate.config.load import ConfigError
from rlformulate.flows.sweep import run_sweep
from rlformulate.studies.state_space.sweep import parse_seeds, summarize
from tests.flows.tiny import QUICK, TINY

pytestmark = pytest.mark.slow


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3] and parse_seeds("5") == [5] and parse_seeds("0,2,4-5") == [0, 2, 4, 5]
    for bad in ("a", "3-1", "1-", ""):
        with pytest.raises(ConfigError, match="--seeds"):
            parse_seeds(bad)


def test_summary_counts_picks_verdicts_and_regret():
    entries = [
        {"seed": 0, "status": "finished", "pick": "A", "verdict": "matches", "spearman": 1.0,
         "regret": {"value": 0.0, "ci_low": 0.0, "ci_high": 0.0}},
        {"seed": 1, "status": "finished", "pick": "B", "verdict": "within noise of the best", "spearman": 0.5,
         "regret": {"value": 2.0, "ci_low": -1.0, "ci_high": 5.0}},
        {"seed": 2, "status": "finished", "pick": "B", "verdict": "does not match", "spearman": -0.5,
         "regret": {"value": 10.0, "ci_low": 6.0, "ci_high": 14.0}},
        {"seed": 3, "status": "failed", "error": "boom", "failed": []},
    ]
    s = summarize(entries)
    assert s["picked"] == {"B": 2, "A": 1} and s["finished"] == 3 and s["failed_seeds"] == [3]
    assert (s["within_noise"], s["matches"], s["judged"]) == (2, 1, 3)
    assert s["regret"] == {"mean": 4.0, "median": 2.0, "max": 10.0}
    assert s["spearman"] == {"mean": pytest.approx(1 / 3), "min": -0.5}


def test_sweep_nests_seed_runs_and_reruns_only_the_failed_seed(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    uri = f"sqlite:///{out / 'mlflow.db'}"
    overrides = TINY + ["name=sweep", "runtime.task_runner=thread"]
    real = rlformulate.studies.state_space.evaluate.assess_candidate  # the half after CQL: FQE and rollouts

    def broken_at_seed_1(cfg, name, *args, **kwargs):
        if cfg.seed == 1 and name == "S_more":
            raise RuntimeError("injected failure at seed 1")
        return real(cfg, name, *args, **kwargs)

    monkeypatch.setattr(rlformulate.studies.state_space.evaluate, "assess_candidate", broken_at_seed_1)
    assert run_sweep(QUICK, overrides, [0, 1], False, out, uri) == 1
    sweep = json.loads((out / "sweep-sweep/sweep.json").read_text())
    by = {e["seed"]: e for e in sweep["entries"]}
    assert by[0]["status"] == "finished" and by[1]["status"] == "incomplete" and by[1]["failed"] == ["S_more"]
    assert sweep["varies"] == ["seed"] and sweep["summary"]["failed_seeds"] == [1]
    assert len(list((out / "datasets").iterdir())) == 1  # the collect config has no seed in it: one dataset
    client = MlflowClient(uri)
    sweep_run = client.get_run(sweep["sweep_run_id"])
    assert sweep_run.info.status == "FAILED" and sweep_run.data.tags["rlformulate.kind"] == "sweep"
    seed0 = client.get_run(by[0]["parent_run_id"])
    assert seed0.data.tags["mlflow.parentRunId"] == sweep["sweep_run_id"] and seed0.data.params["seed"] == "0"
    assert seed0.data.tags["rlformulate.sweep.seed"] == "0"

    monkeypatch.setattr(rlformulate.studies.state_space.evaluate, "assess_candidate", real)
    calls = []
    monkeypatch.setattr(rlformulate.studies.state_space.evaluate, "assess_candidate",
                        lambda cfg, name, *a, **k: calls.append((cfg.seed, name)) or real(cfg, name, *a, **k))
    assert run_sweep(QUICK, overrides, [0, 1], False, out, uri) == 0
    assert calls == [(1, "S_more")]  # seed 0 is reused; seed 1 resumes and redoes only its failed candidate
    again = json.loads((out / "sweep-sweep/sweep.json").read_text())
    by2 = {e["seed"]: e for e in again["entries"]}
    assert by2[0].get("reused") and by2[0]["parent_run_id"] == by[0]["parent_run_id"]
    assert by2[1]["status"] == "finished" and by2[1]["parent_run_id"] == by[1]["parent_run_id"]
    assert again["sweep_run_id"] == sweep["sweep_run_id"]
    assert client.get_run(sweep["sweep_run_id"]).info.status == "FINISHED"
    s = again["summary"]
    assert s["finished"] == 2 and sum(s["picked"].values()) == 2 and s["judged"] == 2
    for e in again["entries"]:  # DOPE's metrics per seed, over its three candidates
        assert e["graded"] == 3 and 0 <= e["covered"] <= 3 and e["coverage"] == pytest.approx(e["covered"] / 3)
        assert 0.0 <= e["normalized_regret_at_1"] <= 1.0
        assert (e["normalized_regret_at_1"] == 0.0) == (e["verdict"] == "matches")
    assert s["coverage"] == {"covered": sum(e["covered"] for e in again["entries"]), "cases": 6,
                             "share": pytest.approx(sum(e["covered"] for e in again["entries"]) / 6)}
    assert s["normalized_regret_at_1"]["max"] == max(e["normalized_regret_at_1"] for e in again["entries"])
    seeds = client.search_runs([sweep["experiment_id"]], f"tags.`mlflow.parentRunId` = '{sweep['sweep_run_id']}'")
    assert sorted(r.data.tags["rlformulate.sweep.seed"] for r in seeds) == ["0", "1"]
    logged = client.download_artifacts(sweep["sweep_run_id"], "sweep.json", str(tmp_path))
    assert json.loads(open(logged).read())["summary"] == s
    assert client.get_run(sweep["sweep_run_id"]).data.metrics["sweep.finished"] == 2


def test_cli_sweep_rejects_bad_seeds_with_exit_2_and_writes_nothing(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "sweep", str(QUICK), "--seeds", "3-1"],
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 2 and "--seeds '3-1': the range 3-1 is empty" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_sweep_rejects_other_kinds_and_vary_data_without_a_collector(tmp_path):
    from rlformulate.studies import load_config
    from rlformulate.studies.state_space.sweep import varied_keys

    cfg = load_config(QUICK, TINY)
    assert varied_keys(cfg, True) == ["seed", "dataset.collect.seed"]
    reward = load_config(QUICK.parent / "reward.quick.yaml")
    with pytest.raises(ConfigError, match="kind 'reward'"):
        varied_keys(reward, False)
