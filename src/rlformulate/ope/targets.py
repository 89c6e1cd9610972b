"""Target policies as action distributions pi(a | s), the form importance sampling needs.

Any object with ``action_probs(observations (N, D)) -> (N, A)`` is a target policy. A greedy
policy (a d3rlpy Q-learner's ``predict``) has no density ratio against most behaviour
policies, so it is made epsilon-soft: :class:`EpsilonSoftGreedy`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class TargetPolicy(Protocol):
    def action_probs(self, observations: np.ndarray) -> np.ndarray:
        """pi(. | s) for each row: (N, D) -> (N, A), rows sum to 1."""
        ...


class EpsilonSoftGreedy:
    """pi(a | s) = epsilon / A + (1 - epsilon) * 1[a == greedy(s)].

    ``predict_fn`` maps observations (N, D) to greedy actions (N,) int, e.g. a d3rlpy
    algorithm's (or a ``ProjectedPolicy``'s) ``predict``. ``epsilon = 0`` is the greedy policy
    itself; the default 0.05 keeps every action's probability at least 0.05 / A.
    """

    def __init__(self, predict_fn: Callable[[np.ndarray], np.ndarray], action_size: int,
                 epsilon: float = 0.05):
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.predict_fn, self.action_size, self.epsilon = predict_fn, int(action_size), float(epsilon)

    def action_probs(self, observations: np.ndarray) -> np.ndarray:  # (N, D) -> (N, A)
        greedy = np.asarray(self.predict_fn(np.asarray(observations, dtype=np.float32))).reshape(-1)
        probs = np.full((len(greedy), self.action_size), self.epsilon / self.action_size)
        probs[np.arange(len(greedy)), greedy.astype(np.int64)] += 1.0 - self.epsilon
        return probs


class TabularPolicy:
    """pi(a | s) = probs[state_fn(s), a] for a finite state space (tests, tabular MDPs).

    ``probs`` is (S, A) with rows summing to 1; ``state_fn`` maps observations (N, D) to state
    indices (N,) int.
    """

    def __init__(self, probs: np.ndarray, state_fn: Callable[[np.ndarray], np.ndarray]):
        probs = np.asarray(probs, dtype=np.float64)
        if probs.ndim != 2 or np.any(probs < 0) or not np.allclose(probs.sum(axis=1), 1.0):
            raise ValueError("TabularPolicy.probs must be (S, A), non-negative, rows summing to 1")
        self.probs, self.state_fn = probs, state_fn

    @property
    def action_size(self) -> int:
        return self.probs.shape[1]

    def action_probs(self, observations: np.ndarray) -> np.ndarray:  # (N, D) -> (N, A)
        return self.probs[np.asarray(self.state_fn(observations), dtype=np.int64)]
