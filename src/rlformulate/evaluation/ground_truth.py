"""Ground truth: greedy rollouts of a candidate's policy in the simulator.

The candidate's transform is applied online (derived noise features get *fresh* noise). Several
environments are stepped in lockstep so that one batched ``predict`` serves them all.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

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
    n_envs = max(1, min(n_envs, episodes))
    envs = [make_env(max_episode_steps=max_episode_steps) for _ in range(n_envs)]
    rng = np.random.default_rng([seed, 0x5EED])  # fresh online noise, not the dataset's
    next_episode = 0
    obs = [None] * n_envs
    active = [False] * n_envs
    ret = np.zeros(n_envs)
    disc = np.zeros(n_envs)
    length = np.zeros(n_envs, dtype=np.int64)
    returns, discounted, lengths = [], [], []

    def start(i: int) -> None:
        nonlocal next_episode
        obs[i], _ = envs[i].reset(seed=seed + next_episode)
        next_episode += 1
        active[i] = True
        ret[i] = disc[i] = 0.0
        length[i] = 0

    for i in range(n_envs):
        start(i)
    try:
        while any(active):
            idx = [i for i in range(n_envs) if active[i]]
            stacked = np.stack([obs[i] for i in idx]).astype(np.float32)
            inputs = {f: stacked[:, k] for k, f in enumerate(features)}
            x = observe(space, inputs, lambda d: rng)
            actions = np.asarray(policy.predict(x)).reshape(-1)
            for i, a in zip(idx, actions):
                obs[i], r, terminated, truncated, info = envs[i].step(int(a))
                if reward is not None:
                    r = reward.of_components(info["reward_components"])
                ret[i] += r
                disc[i] += gamma ** length[i] * r
                length[i] += 1
                if terminated or truncated:
                    returns.append(ret[i])
                    discounted.append(disc[i])
                    lengths.append(length[i])
                    active[i] = False
                    if progress:
                        progress(len(returns))
                    if next_episode < episodes:
                        start(i)
    finally:
        for env in envs:
            env.close()
    return GroundTruth(
        return_mean=float(np.mean(returns)),
        return_std=float(np.std(returns)),
        discounted_mean=float(np.mean(discounted)),
        discounted_std=float(np.std(discounted)),
        length_mean=float(np.mean(lengths)),
        episodes=len(returns),
    )
