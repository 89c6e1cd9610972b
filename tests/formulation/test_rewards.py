import numpy as np
import pytest

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import RewardConfig
from rlformulate.formulation.rewards import build_reward


def test_weighted_sum_of_components(dataset):
    f = build_reward(RewardConfig(), dataset.schema.reward_components)
    np.testing.assert_allclose(f.relabel(dataset), [0.5, 0.5, 10.5, 0.5, 0.5, 0.5, 0.5])
    g = build_reward(RewardConfig(name="g", weights={"goal": 2.0, "cost": 1.0}), dataset.schema.reward_components)
    np.testing.assert_allclose(g.relabel(dataset), [-0.5, -0.5, 19.5, -0.5, -0.5, -0.5, -0.5])
    assert g.of_components({"goal": 1.0, "cost": -1.0, "progress": 5.0}) == 1.0


def test_unknown_component_is_rejected(dataset):
    with pytest.raises(ConfigError, match="reward.weights.fuel"):
        build_reward(RewardConfig(weights={"fuel": 1.0}), dataset.schema.reward_components)
