"""One lockstep rollout loop: several envs stepped side by side, one batched policy call per tick.

The logging rollouts (``rlformulate.collect.rollout``) and the ground-truth rollouts
(``rlformulate.evaluation.ground_truth``) both play a list of episodes, each with its own reset
seed, on a few envs at once. ``lockstep`` is that loop:

- episode k is reset with ``reset_seeds[k]``; the first ``n_envs`` episodes start on envs 0, 1, ...
  and each later one on the env whose episode ended, in env order within a tick;
- every tick, ``act`` gets the running episodes' observations stacked in env order, (B, obs_dim),
  and returns their actions (B,); then each of those envs takes one step;
- an env whose episode ends is reset with the next episode's seed on that same tick, so its first
  observation is in the next tick's batch; an env with no episode left stops.

Why not ``gymnasium.vector.SyncVectorEnv`` (which ``rlformulate.collect.ddqn`` trains with):
gymnasium 1.0.0 resets a finished sub-env on the *next* ``step()``, ignoring that step's action, and
without a seed. The seeds can be handed over by a wrapper, but a restarted env still sits out one
tick, and that changes which rows each batched call gets. Episodes that depend only on their own
seeds (the logging rollouts) come out the same; the ground truth does not: its online noise of
derived features is one draw per tick for the running rows, and a stochastic target policy draws
from one generator per call, so their numbers change (tests/evaluation/test_ground_truth.py pins
them; gymnasium 1.1's same-step autoreset is not available under d3rlpy's pin of 1.0.0).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, NamedTuple

import gymnasium
import numpy as np

__all__ = ["Step", "lockstep"]


class Step(NamedTuple):
    """One env step of episode ``episode`` (its index in ``reset_seeds``)."""

    episode: int
    obs: np.ndarray  # (obs_dim,) the observation the action was chosen on
    action: int
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]


def lockstep(
    make_env: Callable[[], gymnasium.Env],
    reset_seeds: Sequence[int],  # (n_episodes,) the reset seed of each episode
    act: Callable[[list[int], list[gymnasium.Env], np.ndarray], np.ndarray],  # (episodes, envs, (B, obs_dim)) -> (B,)
    n_envs: int,
) -> Iterator[Step]:
    """Play one episode per reset seed on ``min(n_envs, len(reset_seeds))`` envs; yield every step, tick by tick.

    A step that ends its episode is yielded before the env is reset for the next one. The envs are
    closed when the last episode ends (or the generator is closed).
    """
    n = min(n_envs, len(reset_seeds))
    envs = [make_env() for _ in range(n)]
    episode = [-1] * n  # the episode each env is playing; -1: none left
    obs: list[Any] = [None] * n
    next_episode = 0

    def start(i: int) -> None:
        nonlocal next_episode
        if next_episode < len(reset_seeds):
            episode[i] = next_episode
            obs[i], _ = envs[i].reset(seed=int(reset_seeds[next_episode]))
            next_episode += 1
        else:
            episode[i] = -1

    try:
        for i in range(n):
            start(i)
        while True:
            active = [i for i in range(n) if episode[i] >= 0]
            if not active:
                return
            actions = np.asarray(act([episode[i] for i in active], [envs[i] for i in active],
                                     np.stack([obs[i] for i in active]))).reshape(-1)
            for i, a in zip(active, actions):
                next_obs, reward, terminated, truncated, info = envs[i].step(int(a))
                yield Step(episode[i], obs[i], int(a), reward, bool(terminated), bool(truncated), info)
                obs[i] = next_obs
                if terminated or truncated:
                    start(i)
    finally:
        for env in envs:
            env.close()
