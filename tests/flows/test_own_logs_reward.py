"""``kind: reward`` on a user's file: candidate rewards are weighted sums of the components named as the file has them."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rlformulate.config.sections import RewardConfig, TableSchemaConfig
from rlformulate.data.user_files import read_user_file
from rlformulate.formulation.rewards import build_reward
from tests.data.test_user_file_rejected import run_rejected
from tests.flows.test_own_logs_example import ROOT, TINY
from tests.own_logs import FEATURES, REWARDS, SCHEMA, sessions_frame, write_kind_config

REWARD_STUDY = {"rewards": REWARDS, "good": "train:best", "bad": "random"}


def test_each_candidate_is_the_weighted_sum_of_the_file_s_own_columns(tmp_path):
    frame = sessions_frame(n_sessions=3, n_steps=5)
    frame.to_csv(tmp_path / "s.csv", index=False)
    data = read_user_file(tmp_path / "s.csv", TableSchemaConfig.model_validate(SCHEMA))
    rows = frame.set_index(["session_id", "t"]).loc[list(zip(data.frame["session_id"], data.frame["t"] + 1))]
    by_hand = {"r1": rows["task_error"] + rows["idle_penalty"], "r2": rows["bonus"],
               "r3": rows["task_error"] + rows["idle_penalty"] + 0.5 * rows["bonus"]}
    for r in REWARDS:
        reward = build_reward(RewardConfig.model_validate(r), data.schema.reward_components)
        np.testing.assert_allclose(reward.relabel(data), by_hand[r["name"]].to_numpy(), rtol=0, atol=1e-12)


def test_a_reward_naming_a_component_the_file_does_not_log_is_rejected(tmp_path, monkeypatch, capsys):
    rewards = [*REWARDS[:2], {"name": "r3", "weights": {"task_error": 1.0, "bonnus": 0.5}}]
    config = write_kind_config(tmp_path, sessions_frame(), "reward", **{**REWARD_STUDY, "rewards": rewards})
    err = run_rejected(tmp_path, monkeypatch, capsys, config)
    assert "rewards[2].weights.bonnus: unknown reward component; the dataset logs " \
           "['task_error', 'idle_penalty', 'bonus']" in err


@pytest.mark.slow
def test_a_reward_study_runs_on_a_user_s_file(tmp_path, shared_api):
    config = write_kind_config(tmp_path, sessions_frame(n_sessions=6, n_steps=12), "reward", **REWARD_STUDY)
    out = tmp_path / "outputs"
    sets = [a for s in TINY for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(config), *sets, "--output-dir", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "my-reward/result.json").read_text())
    assert result["kind"] == "reward" and result["dataset"]["action_labels"] == {"auto": 0, "manual": 1, "off": 2}
    assert result["state"]["features"] == [c for cols in FEATURES.values() for c in cols]  # S_orig: every feature
    by = {c["name"]: c for c in result["candidates"]}
    assert list(by) == ["r1", "r2", "r3"] and all(c["status"] == "finished" for c in by.values())
    assert [by[r["name"]]["weights"] for r in REWARDS] == [r["weights"] for r in REWARDS]
    for c in by.values():  # one FQE value per episode of the file, for each policy
        assert c["separation"]["n_good"] == c["separation"]["n_bad"] == 6
    diff = {n: c["separation"]["mean_difference"] for n, c in by.items()}
    assert result["ranking"] == sorted(diff, key=diff.get, reverse=True) and result["selected"] == result["ranking"][0]
    assert result["policies"]["good"]["handle"]["action_size"] == 3
    assert f"selected: {result['selected']}" in proc.stdout
