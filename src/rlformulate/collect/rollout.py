"""Epsilon-greedy rollouts of Lunar Lander, several envs stepped in lockstep (``rlformulate.collect.lockstep``).

One policy call per lockstep tick serves every running env (one ``algo.predict`` on the
stacked observations), which is what makes logging 100k steps take seconds.

Every episode owns a ``numpy.random.SeedSequence``: it seeds the env's ``reset`` and the
episode's own generator for the epsilon draws. The data therefore depend only on the
seeds, not on how many envs run side by side or in which order episodes finish.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import closing
from dataclasses import dataclass
from typing import Protocol

import gymnasium
import numpy as np

from rlformulate.collect.lockstep import lockstep
from rlformulate.envs.lunarlander import (
    ACTION_SIZE,
    FEATURES,
    REWARD_COMPONENTS,
    heuristic_action,
    make_env,
)

__all__ = [
    "EpisodeLog",
    "GreedyPolicy",
    "HeuristicPolicy",
    "QPolicy",
    "UniformPolicy",
    "env_reset_seed",
    "episode_seeds",
    "epsilon_greedy_prob",
    "run_episodes",
]


class GreedyPolicy(Protocol):
    """Deterministic base policy that epsilon-greedy mixes with uniform actions."""

    def greedy_actions(
        self, envs: Sequence[gymnasium.Env], obs: np.ndarray
    ) -> np.ndarray:
        """Actions for ``obs`` (shape ``(n, 8)``, row i from ``envs[i]``); shape ``(n,)``."""
        ...


class UniformPolicy:
    """Placeholder base policy for ``random`` (epsilon = 1 never uses it)."""

    def greedy_actions(self, envs: Sequence[gymnasium.Env], obs: np.ndarray) -> np.ndarray:
        return np.zeros(len(obs), dtype=np.int64)


class HeuristicPolicy:
    """gymnasium's built-in Lunar Lander controller."""

    def greedy_actions(self, envs: Sequence[gymnasium.Env], obs: np.ndarray) -> np.ndarray:
        return np.array(
            [heuristic_action(env, o) for env, o in zip(envs, obs)], dtype=np.int64
        )


class QPolicy:
    """Greedy policy of a d3rlpy Q-learning algorithm (``algo.predict``)."""

    def __init__(self, algo: object):
        self.algo = algo

    def greedy_actions(self, envs: Sequence[gymnasium.Env], obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.algo.predict(obs), dtype=np.int64)  # type: ignore[attr-defined]


def epsilon_greedy_prob(epsilon: float, is_greedy: np.ndarray | bool) -> np.ndarray:
    """P(logged action) under epsilon-greedy: (1-eps)+eps/4 if greedy, else eps/4."""
    return np.where(is_greedy, (1.0 - epsilon) + epsilon / ACTION_SIZE, epsilon / ACTION_SIZE)


@dataclass
class EpisodeLog:
    """One logged episode of T steps."""

    observations: np.ndarray  # (T, 8) float32, observation before the action
    actions: np.ndarray  # (T,) int64
    probs: np.ndarray  # (T,) float64, behaviour probability of the logged action
    rewards: np.ndarray  # (T,) float64, env reward
    components: np.ndarray  # (T, 3) float64, REWARD_COMPONENTS order
    terminated: bool  # the last step terminated the episode
    truncated: bool  # the last step hit the time limit (never both)

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())


def episode_seeds(seed: int, *key: int, n: int) -> list[np.random.SeedSequence]:
    """``n`` independent episode seeds in the namespace ``key`` of root ``seed``."""
    return [np.random.SeedSequence(seed, spawn_key=(*key, i)) for i in range(n)]


def env_reset_seed(seq: np.random.SeedSequence) -> int:
    """The ``env.reset(seed=...)`` value of the episode seeded by ``seq``."""
    return int(np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, 0)).generate_state(1)[0])


class _Episode:
    """What is logged of one episode while it runs, and its generator of epsilon draws."""

    def __init__(self, seq: np.random.SeedSequence):
        act_seq = np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, 1))
        self.rng = np.random.default_rng(act_seq)
        self.observations: list[np.ndarray] = []
        self.actions: list[int] = []
        self.probs: list[float] = []
        self.rewards: list[float] = []
        self.components: list[tuple[float, ...]] = []

    def finish(self, terminated: bool, truncated: bool) -> EpisodeLog:
        return EpisodeLog(
            observations=np.asarray(self.observations, dtype=np.float32).reshape(-1, len(FEATURES)),
            actions=np.asarray(self.actions, dtype=np.int64),
            probs=np.asarray(self.probs, dtype=np.float64),
            rewards=np.asarray(self.rewards, dtype=np.float64),
            components=np.asarray(self.components, dtype=np.float64).reshape(-1, len(REWARD_COMPONENTS)),
            terminated=terminated,
            truncated=truncated,
        )


def run_episodes(
    policy: GreedyPolicy,
    epsilon: float,
    seeds: Sequence[np.random.SeedSequence],
    max_episode_steps: int = 1000,
    n_envs: int = 16,
    on_episode_end: Callable[[EpisodeLog], None] | None = None,
) -> list[EpisodeLog]:
    """Plays one epsilon-greedy episode per seed; returns them in ``seeds`` order.

    Args:
        policy: Base policy; called once per tick on the stacked running observations.
        epsilon: Probability of a uniformly random action at each step.
        seeds: One ``SeedSequence`` per episode (see ``episode_seeds``).
        max_episode_steps: Time limit; a step that both terminates and hits the limit
            is logged as terminated only.
        n_envs: Envs stepped in lockstep (only affects speed, not the data).
        on_episode_end: Called with each finished episode (e.g. a progress bar).
    """
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be in [0, 1]; got {epsilon}")
    running: dict[int, _Episode] = {}  # by index in ``seeds``
    results: list[EpisodeLog | None] = [None] * len(seeds)

    def act(indices: list[int], envs: list[gymnasium.Env], obs: np.ndarray) -> np.ndarray:
        greedy = policy.greedy_actions(envs, obs) if epsilon < 1.0 else np.zeros(len(indices), dtype=np.int64)
        actions = np.empty(len(indices), dtype=np.int64)
        for k, index in enumerate(indices):
            if index not in running:
                running[index] = _Episode(seeds[index])
            run = running[index]
            # Always draw both numbers so the stream does not depend on epsilon.
            explore = run.rng.random() < epsilon
            random_action = int(run.rng.integers(ACTION_SIZE))
            actions[k] = random_action if explore else int(greedy[k])
            run.probs.append(float(epsilon_greedy_prob(epsilon, actions[k] == int(greedy[k]))))
        return actions

    steps = lockstep(lambda: make_env(max_episode_steps=max_episode_steps),
                     [env_reset_seed(seq) for seq in seeds], act, n_envs)
    with closing(steps):
        for step in steps:
            run = running[step.episode]
            comps = step.info["reward_components"]
            run.observations.append(step.obs)
            run.actions.append(step.action)
            run.rewards.append(float(step.reward))
            run.components.append(tuple(comps[name] for name in REWARD_COMPONENTS))
            if step.terminated or step.truncated:
                log = running.pop(step.episode).finish(step.terminated, step.truncated and not step.terminated)
                results[step.episode] = log
                if on_episode_end is not None:
                    on_episode_end(log)
    assert all(r is not None for r in results)
    return results  # type: ignore[return-value]
