"""Greedy rollouts in the simulator, pinned to the numbers of the lockstep loop before issue 31's item 5 moved it.

Each case fixes the episode seeds, the online noise of a derived feature (drawn once per lockstep tick for the
rows of the running envs, in env order) and, for the stochastic policy, the rows each ``predict`` call gets:
a loop that resets a finished env one tick later, or batches other rows, gives other numbers.
"""

from dataclasses import astuple

import numpy as np
import pytest

from rlformulate.config.sections import CandidateConfig
from rlformulate.envs.lunarlander import FEATURES
from rlformulate.evaluation.ground_truth import GroundTruth, rollout
from rlformulate.formulation.spaces import build_space

SPACE = build_space(CandidateConfig(name="S_noisy", features=["x", "y", "vx", "vy", "angle", "angular_velocity"],
                                    derived=[{"name": "noise_0", "transform": "gaussian_noise", "params": {"std": 1.0}}]),
                    {"lander": list(FEATURES)}, 0)


class Linear:
    """argmax of a fixed linear score of the 7 columns; the noise column has weight 0.8."""

    W = np.array([[0.1, -2.0, 0.0, 2.0], [0.0, 0.3, -0.5, 0.0], [0.0, -1.0, 0.0, 1.0], [0.0, 0.0, -3.0, 0.0],
                  [0.0, 3.0, 0.0, -3.0], [0.0, 1.0, 0.0, -1.0], [0.8, 0.0, 0.0, -0.8]], dtype=np.float32)

    def predict(self, x):
        return np.argmax(x @ self.W, axis=1)


class Stochastic(Linear):
    """The same score plus Gumbel noise from the policy's own generator, as EpsilonSoftPolicy draws."""

    def __init__(self):
        self.rng = np.random.default_rng(5)

    def predict(self, x):
        return np.argmax(x @ self.W + self.rng.gumbel(size=(len(x), 4)), axis=1)


class Reward:
    def of_components(self, c):
        return c["terminal"] + 0.5 * c["fuel"] + c["state_shaping"]


@pytest.mark.parametrize("policy, kwargs, expected", [
    (Linear, dict(episodes=7, gamma=0.99, seed=3, n_envs=3, max_episode_steps=150),
     GroundTruth(-693.4235313006839, 185.66899763808942, -424.9977800469192, 88.25486438245056, 73.85714285714286, 7)),
    (Stochastic, dict(episodes=7, gamma=0.98, seed=3, n_envs=3, max_episode_steps=150),
     GroundTruth(-629.6642216039116, 211.75686073570643, -219.6361933229845, 74.34329648751316, 78.85714285714286, 7)),
    (Stochastic, dict(episodes=5, gamma=0.99, seed=11, n_envs=8, max_episode_steps=400, reward=Reward()),
     GroundTruth(-440.694059387205, 47.42033333879178, -258.8845509593326, 63.36573316030808, 76.2, 5)),
    (Linear, dict(episodes=4, gamma=0.99, seed=0, n_envs=1, max_episode_steps=100),
     GroundTruth(-573.4871271085203, 136.82995492237166, -364.6080162691984, 68.51437122281928, 69.0, 4)),
    (Linear, dict(episodes=5, gamma=0.99, seed=21, n_envs=2, max_episode_steps=40),  # every episode hits the limit
     GroundTruth(-183.7458768442835, 57.7490766572731, -143.99151366473603, 45.37522220120454, 40.0, 5)),
], ids=["linear", "stochastic", "more-envs-than-episodes-own-reward", "one-env", "time-limit"])
def test_rollout_pinned(policy, kwargs, expected):
    seen = []
    got = rollout(policy(), SPACE, "LunarLander-v3", progress=seen.append, **kwargs)
    # to the last bits but one: other CPUs round a standard deviation's sum differently (1 ulp seen on an AMD EPYC),
    # while a loop that steps, resets or batches differently moves every number far more
    assert astuple(got) == pytest.approx(astuple(expected), rel=1e-13, abs=0)
    assert seen == list(range(1, expected.episodes + 1))
