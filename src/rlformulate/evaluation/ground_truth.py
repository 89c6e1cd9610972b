"""Ground truth: greedy rollouts of a candidate's policy in the simulator.

The candidate's transform is applied online (derived noise features get *fresh* noise). Several
environments are stepped in lockstep (``rlformulate.collect.lockstep``) so that one batched
``predict`` serves them all; episode k is reset with seed ``seed + k``.
"""

from __future__ import annotations

from contextlib import closing
from dataclasses import asdict, dataclass

import numpy as np

from rlformulate.collect.lockstep import lockstep
from rlformulate.formulation.spaces import StateSpace, observe


@dataclass(frozen=True)
class GroundTruth:
    return_mean: float  # undiscounted (the paper's column)
    return_std: float
    discounted_mean: float  # what FQE estimates
    discounted_std: float
    length_mean: float
    episodes: int

    @property
    def return_se(self) -> float:
        """Standard error of ``return_mean`` over the rollout episodes."""
        return self.return_std / max(1, self.episodes) ** 0.5

    @property
    def discounted_se(self) -> float:
        """Standard error of ``discounted_mean`` over the rollout episodes."""
        return self.discounted_std / max(1, self.episodes) ** 0.5

    def to_dict(self) -> dict:
        return {**asdict(self), "return_se": self.return_se, "discounted_se": self.discounted_se}


def env_factory(env_id: str):
    """(make_env, feature names) of a built-in simulator."""
    if env_id == "LunarLander-v3":
        from rlformulate.envs.lunarlander import FEATURES, make_env

        return make_env, list(FEATURES)
    if env_id == "rlformulate/MATB-v0":
        from rlformulate.envs.matb import FEATURES, make_env

        return make_env, list(FEATURES)
    raise ValueError(f"no simulator registered for {env_id!r}")


def rollout(
    policy,  # anything with predict((B, dim) float32) -> (B,) actions
    space: StateSpace,
    env_id: str,
    episodes: int,
    gamma: float,
    seed: int,
    n_envs: int = 8,
    max_episode_steps: int = 1000,
    reward=None,  # RewardFunction over info["reward_components"]; None = env reward
    progress=None,  # optional callable(n_finished_episodes)
) -> GroundTruth:
    make_env, features = env_factory(env_id)
    rng = np.random.default_rng([seed, 0x5EED])  # fresh online noise, not the dataset's
    ret = np.zeros(episodes)
    disc = np.zeros(episodes)
    length = np.zeros(episodes, dtype=np.int64)
    returns, discounted, lengths = [], [], []

    def act(_episodes, _envs, obs: np.ndarray) -> np.ndarray:
        stacked = obs.astype(np.float32)
        x = observe(space, {f: stacked[:, k] for k, f in enumerate(features)}, lambda d: rng)
        return np.asarray(policy.predict(x)).reshape(-1)

    steps = lockstep(lambda: make_env(max_episode_steps=max_episode_steps),
                     [seed + k for k in range(episodes)], act, max(1, n_envs))
    with closing(steps):
        for step in steps:
            k, r = step.episode, step.reward
            if reward is not None:
                r = reward.of_components(step.info["reward_components"])
            ret[k] += r
            disc[k] += gamma ** length[k] * r
            length[k] += 1
            if step.terminated or step.truncated:
                returns.append(ret[k])
                discounted.append(disc[k])
                lengths.append(length[k])
                if progress:
                    progress(len(returns))
    return GroundTruth(
        return_mean=float(np.mean(returns)),
        return_std=float(np.std(returns)),
        discounted_mean=float(np.mean(discounted)),
        discounted_std=float(np.std(discounted)),
        length_mean=float(np.mean(lengths)),
        episodes=len(returns),
    )
