"""Policy wrappers, and the saved form of a trained policy (``save_policy``).

``ProjectedPolicy`` lets a d3rlpy FQE fitted on the *union* state space evaluate a policy that
was trained on a subset of it (the paper's method). d3rlpy's FQE calls
``algo.impl.predict_best_action(next_obs)`` on its own (union) observations and
``algo.predict(obs)`` on numpy arrays; both are routed through the projection here. The inner
algorithm's observation scaler, which its impl would otherwise skip, is applied too.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import torch

from rlformulate.files import file_sha256, replace_dir, staging_dir, write_atomic
from rlformulate.formulation.spaces import StateSpace


class _ProjectedImpl:
    def __init__(self, algo, index: np.ndarray):
        self._algo = algo
        self._index = torch.as_tensor(index, dtype=torch.long)

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:  # x: (B, D_union)
        x = x.index_select(1, self._index.to(x.device))
        scaler = self._algo.observation_scaler
        if scaler is not None:
            x = scaler.transform(x)
        return self._algo.impl.predict_best_action(x)


class ProjectedPolicy:
    """A d3rlpy Q-learning algorithm seen through a projection of the union observations."""

    def __init__(self, algo, index: np.ndarray):
        if algo.impl is None:
            raise ValueError("the policy must be trained (or built) before it is wrapped")
        self.algo = algo
        self.index = np.asarray(index, dtype=np.int64)
        self.impl = _ProjectedImpl(algo, self.index)

    def predict(self, x: np.ndarray) -> np.ndarray:  # (B, D_union) -> (B,)
        return self.algo.predict(np.asarray(x, dtype=np.float32)[:, self.index])

    def sample_action(self, x: np.ndarray) -> np.ndarray:
        return self.algo.sample_action(np.asarray(x, dtype=np.float32)[:, self.index])

    def save_policy(self, fname: str) -> None:
        self.algo.save_policy(fname)

    def __getattr__(self, name: str):
        """``target_action_probs`` of a stochastic inner policy, seen through the projection (B, D_union) -> (B, A)."""
        algo = self.__dict__.get("algo")
        if name == "target_action_probs" and callable(getattr(algo, name, None)):
            index = torch.as_tensor(self.__dict__["index"], dtype=torch.long)
            return lambda x: algo.target_action_probs(x.index_select(1, index.to(x.device)))
        raise AttributeError(name)


class EpsilonSoftPolicy:
    """Acts like ``policy`` with probability 1 - epsilon, uniformly at random otherwise.

    pi(a | s) = epsilon / A + (1 - epsilon) [a = greedy(s)]: the target the importance-weighted
    estimators value (``rlformulate.ope.targets.EpsilonSoftGreedy``), so its rollouts are their truth.
    """

    def __init__(self, policy, action_size: int, epsilon: float, seed: int = 0):
        self.policy, self.action_size, self.epsilon = policy, int(action_size), float(epsilon)
        self._rng = np.random.default_rng([seed, 0xE50F7])

    def predict(self, x: np.ndarray) -> np.ndarray:  # (B, D) -> (B,)
        greedy = np.asarray(self.policy.predict(x)).reshape(-1)
        explore = self._rng.random(len(greedy)) < self.epsilon
        return np.where(explore, self._rng.integers(self.action_size, size=len(greedy)), greedy)

    def target_action_probs(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B, A)
        """pi(. | s) for FQE's expected target (``rlformulate.ope.fqe.expected``): the values DR and WDR need."""
        greedy = self.policy.impl.predict_best_action(x).long().view(-1)
        probs = torch.full((x.shape[0], self.action_size), self.epsilon / self.action_size, device=x.device)
        probs[torch.arange(x.shape[0], device=x.device), greedy] += 1.0 - self.epsilon
        return probs


class RandomPolicy:
    """The uniform random baseline, shaped like a d3rlpy algorithm for FQE and rollouts."""

    observation_scaler = None

    def __init__(self, action_size: int, seed: int = 0):
        self.action_size = action_size
        self.impl = self
        self._rng = np.random.default_rng(seed)
        self._gen = torch.Generator().manual_seed(seed)

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B,)
        return torch.randint(self.action_size, (x.shape[0],), generator=self._gen).to(x.device)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self._rng.integers(self.action_size, size=len(x))

    sample_action = predict

    def target_action_probs(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B, A): uniform
        """pi(. | s) for FQE's expected target (``rlformulate.ope.fqe.expected``)."""
        return torch.full((x.shape[0], self.action_size), 1.0 / self.action_size, device=x.device)


class ConstantPolicy:
    """The same action in every state (e.g. MATB's 0, no automation), shaped like a d3rlpy algorithm."""

    observation_scaler = None

    def __init__(self, action: int, action_size: int):
        if not 0 <= int(action) < int(action_size):
            raise ValueError(f"action {action} is not one of the {action_size} actions (0 to {int(action_size) - 1})")
        self.action, self.action_size = int(action), int(action_size)
        self.impl = self

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B,)
        return torch.full((x.shape[0],), self.action, dtype=torch.int64, device=x.device)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.full(len(x), self.action, dtype=np.int64)

    sample_action = predict

    def target_action_probs(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B, A): one-hot
        """pi(. | s) for FQE's expected target (``rlformulate.ope.fqe.expected``)."""
        probs = torch.zeros((x.shape[0], self.action_size), device=x.device)
        probs[:, self.action] = 1.0
        return probs


def save_policy(algo, space: StateSpace, action_size: int, out_dir: Path,
                action_labels: list[str] | None = None) -> Path:
    """A self-describing policy: ``policy.d3`` plus the features it expects, in order.

    ``action_labels`` (a user's file with labelled actions: label of index 0, 1, ...) go into
    ``policy.json`` too, so the registered pyfunc answers in the user's labels.

    The directory is written as one unit: into a new directory beside ``out_dir``, which then
    replaces it. A reader (or a crash) never sees a ``policy.d3`` without its ``policy.json``.
    """
    out_dir = Path(out_dir)
    labels = {} if action_labels is None else {"action_labels": list(action_labels)}
    staged = staging_dir(out_dir)
    try:
        if isinstance(algo, RandomPolicy):
            meta = {"policy": "random", "action_size": action_size, **labels}
        else:
            algo.save(str(staged / "policy.d3"))
            meta = {
                "sha256": file_sha256(staged / "policy.d3"),  # checked at load
                "features": space.columns,
                "derived": [d.spec.model_dump() for d in space.derived],
                "action_size": action_size,
                **labels,
            }
        write_atomic(staged / "policy.json", json.dumps(meta, indent=2))
        return replace_dir(staged, out_dir)
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        raise
