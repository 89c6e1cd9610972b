"""Logged episodes as flat per-step arrays: the one input every OPE estimator reads.

Rows are steps, grouped into contiguous episodes; ``episode_starts`` holds the offsets, so
episode ``e`` is rows ``episode_starts[e]:episode_starts[e + 1]``. Estimators that work per
time step use :meth:`EpisodeBatch.pad`, an (E, T_max) view in which every episode is padded
after its last step (the usual absorbing-state convention: reward 0, importance ratio 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True, eq=False)
class EpisodeBatch:
    observations: np.ndarray  # (N, D) float32, s_t
    actions: np.ndarray  # (N,) int64, a_t in [0, action_size)
    rewards: np.ndarray  # (N,) float64, r_t
    behavior_probs: np.ndarray  # (N,) float64, mu(a_t | s_t) of the logged action, in (0, 1]
    terminals: np.ndarray  # (N,) bool, True on an episode's last step if it ended in a terminal state
    episode_starts: np.ndarray  # (E + 1,) int64 row offsets; starts[0] == 0, starts[-1] == N
    action_size: int

    def __post_init__(self) -> None:
        n = len(self.actions)
        for field, arr in (("observations", self.observations), ("rewards", self.rewards),
                           ("behavior_probs", self.behavior_probs), ("terminals", self.terminals)):
            if len(arr) != n:
                raise ValueError(f"EpisodeBatch.{field} has {len(arr)} rows but actions has {n}")
        if self.observations.ndim != 2:
            raise ValueError(f"EpisodeBatch.observations must be (N, D), got shape {self.observations.shape}")
        s = self.episode_starts
        if s.ndim != 1 or len(s) < 2 or s[0] != 0 or s[-1] != n or np.any(np.diff(s) <= 0):
            raise ValueError(
                "EpisodeBatch.episode_starts must be strictly increasing offsets from 0 to N "
                f"(N={n}), one more than the number of episodes; got {s[:5]}...{s[-3:]}"
            )
        bad = np.flatnonzero((self.actions < 0) | (self.actions >= self.action_size))
        if bad.size:
            raise ValueError(f"EpisodeBatch.actions, row {bad[0]}: action {self.actions[bad[0]]} "
                             f"is outside [0, {self.action_size})")
        bad = np.flatnonzero(~((self.behavior_probs > 0) & (self.behavior_probs <= 1)))
        if bad.size:
            raise ValueError(f"EpisodeBatch.behavior_probs, row {bad[0]}: {self.behavior_probs[bad[0]]} "
                             "is not in (0, 1]; a logged action must have positive behaviour probability")

    @classmethod
    def from_arrays(
        cls,
        observations: np.ndarray,  # (N, D)
        actions: np.ndarray,  # (N,) or (N, 1)
        rewards: np.ndarray,  # (N,) or (N, 1)
        behavior_probs: np.ndarray,  # (N,) mu(a_t | s_t) of the logged action
        terminals: np.ndarray,  # (N,)
        episode_ids: np.ndarray,  # (N,) any labels, each episode's rows contiguous and in step order
        action_size: int,
    ) -> EpisodeBatch:
        """Build a batch from per-step columns (e.g. a logged table's columns)."""
        ids = np.asarray(episode_ids).reshape(-1)
        change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
        starts = np.concatenate([[0], change, [len(ids)]]).astype(np.int64)
        if len(np.unique(ids)) != len(starts) - 1:
            raise ValueError("episode_ids: the rows of each episode must be contiguous; sort the "
                             "table by (episode, step) first")
        return cls(
            observations=np.asarray(observations, dtype=np.float32).reshape(len(ids), -1),
            actions=np.asarray(actions).reshape(-1).astype(np.int64),
            rewards=np.asarray(rewards, dtype=np.float64).reshape(-1),
            behavior_probs=np.asarray(behavior_probs, dtype=np.float64).reshape(-1),
            terminals=np.asarray(terminals).reshape(-1).astype(bool),
            episode_starts=starts,
            action_size=int(action_size),
        )

    @property
    def n_steps(self) -> int:
        return len(self.actions)

    @property
    def n_episodes(self) -> int:
        return len(self.episode_starts) - 1

    @cached_property
    def lengths(self) -> np.ndarray:  # (E,) int64
        return np.diff(self.episode_starts)

    @cached_property
    def max_length(self) -> int:
        return int(self.lengths.max())

    @cached_property
    def episode_index(self) -> np.ndarray:  # (N,) int64, the episode of each row
        return np.repeat(np.arange(self.n_episodes), self.lengths)

    @cached_property
    def steps(self) -> np.ndarray:  # (N,) int64, t within the episode
        return np.arange(self.n_steps) - np.repeat(self.episode_starts[:-1], self.lengths)

    @property
    def initial_observations(self) -> np.ndarray:  # (E, D)
        return self.observations[self.episode_starts[:-1]]

    @cached_property
    def mask(self) -> np.ndarray:  # (E, T_max) bool, True where the episode has a step
        return np.arange(self.max_length)[None, :] < self.lengths[:, None]

    def pad(self, values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """Per-step ``values`` (N,) as an (E, T_max) array, ``fill`` after each episode's end."""
        out = np.full((self.n_episodes, self.max_length), fill, dtype=np.result_type(values, fill))
        out[self.episode_index, self.steps] = values
        return out

    def subset(self, episode_indices: np.ndarray) -> EpisodeBatch:
        """The batch of the given episodes, in that order; repeats allowed (bootstrap)."""
        idx = np.asarray(episode_indices, dtype=np.int64).reshape(-1)
        if idx.size == 0:
            raise ValueError("EpisodeBatch.subset needs at least one episode")
        if idx.min() < 0 or idx.max() >= self.n_episodes:
            raise IndexError(f"episode index out of range [0, {self.n_episodes})")
        lengths = self.lengths[idx]
        starts = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        rows = np.repeat(self.episode_starts[idx] - starts[:-1], lengths) + np.arange(starts[-1])
        return EpisodeBatch(
            observations=self.observations[rows],
            actions=self.actions[rows],
            rewards=self.rewards[rows],
            behavior_probs=self.behavior_probs[rows],
            terminals=self.terminals[rows],
            episode_starts=starts,
            action_size=self.action_size,
        )

    def discounted_returns(self, gamma: float) -> np.ndarray:  # (E,)
        """G_e = sum_t gamma^t r_t for each episode."""
        return np.add.reduceat(self.rewards * gamma ** self.steps.astype(np.float64),
                               self.episode_starts[:-1])
