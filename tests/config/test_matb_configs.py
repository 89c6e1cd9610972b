"""The shipped MATB-II configs use the simulator's documented reward weights."""

from pathlib import Path

import pytest

from rlformulate import load_config
from rlformulate.envs.matb import R1_WEIGHTS, R2_WEIGHTS, r3_weights

CONFIGS = Path(__file__).resolve().parents[2] / "configs/matb"


@pytest.mark.parametrize("name", ["reward.yaml", "reward.quick.yaml"])
def test_reward_configs_use_r1_r2_r3_and_train_the_good_policy_on_r3(name):
    cfg = load_config(CONFIGS / name)
    weights = {r.name: r.weights for r in cfg.rewards}
    assert weights == {"r1": R1_WEIGHTS, "r2": R2_WEIGHTS, "r3": r3_weights()}
    assert cfg.policy_reward.weights == r3_weights()  # not the default (every component at weight 1)


@pytest.mark.parametrize("name", ["state_space.yaml", "state_space.quick.yaml"])
def test_state_space_configs_use_r3(name):
    assert load_config(CONFIGS / name).reward.weights == r3_weights()
