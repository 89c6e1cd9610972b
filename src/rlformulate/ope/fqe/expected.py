"""FQE for stochastic target policies: the target takes the expectation over pi(a' | s').

d3rlpy's DiscreteFQE evaluates a greedy policy: its target is Q(s', pi(s')) with
``pi(s') = algo.predict_best_action(s')``. For a stochastic policy (the uniform random baseline,
an epsilon-soft target) one sampled action per transition gives a noisy target with the right
mean only in expectation over many updates, and V(s0) = Q(s0, one sampled action) is worse: at
paper scale the random policy was valued at -338.7 against a truth of -108.6. Here the target is

    y = r + gamma * sum_a pi(a | s') Q_target(s', a)

``ExpectedDiscreteFQEImpl`` extends d3rlpy's ``DiscreteFQEImpl.compute_target`` and nothing
else: its update, loss and target sync are d3rlpy's. A policy that is stochastic says so with
``target_action_probs(x: Tensor (B, D)) -> Tensor (B, A)``; ``StochasticTarget`` presents it to
FQE so that the update's ``predict_best_action`` call returns those probabilities, which the
extended ``compute_target`` recognises by their shape (B, A) against actions' (B,).
"""

from __future__ import annotations

import numpy as np
import torch
from d3rlpy.ope import DiscreteFQE
from d3rlpy.ope.torch.fqe_impl import DiscreteFQEImpl


class ExpectedDiscreteFQEImpl(DiscreteFQEImpl):
    def compute_target(self, batch, next_actions: torch.Tensor) -> torch.Tensor:
        if next_actions.dim() == 1:  # a deterministic policy's actions: d3rlpy's own target
            return super().compute_target(batch, next_actions)
        with torch.no_grad():
            q = self._targ_q_func_forwarder.compute_target(batch.next_observations)  # (B, A)
            return (q * next_actions).sum(dim=1, keepdim=True)  # (B, 1)


class ExpectedDiscreteFQE(DiscreteFQE):
    """d3rlpy's DiscreteFQE whose impl computes the expected target (same modules and state)."""

    def inner_create_impl(self, observation_shape, action_size: int) -> None:
        super().inner_create_impl(observation_shape, action_size)
        self._impl.__class__ = ExpectedDiscreteFQEImpl  # a subclass adding no state: only compute_target differs


class StochasticTarget:
    """A stochastic policy as FQE's evaluated algorithm: ``impl.predict_best_action`` gives pi(. | s), (B, A)."""

    observation_scaler = None

    def __init__(self, policy):
        self.policy = policy
        self.impl = self

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B, A)
        return self.policy.target_action_probs(x)

    def predict(self, x: np.ndarray) -> np.ndarray:  # a sampled action, for whoever asks for one
        return self.policy.predict(x)


def is_stochastic(policy) -> bool:
    return callable(getattr(policy, "target_action_probs", None))


def expected_values(fqe, policy, observations: np.ndarray) -> np.ndarray:
    """V(s) = sum_a pi(a | s) Q(s, a) per state, (n,)."""
    obs = np.asarray(observations, dtype=np.float32)
    with torch.no_grad():
        probs = policy.target_action_probs(torch.as_tensor(obs)).numpy()  # (n, A)
    q = np.stack([np.asarray(fqe.predict_value(obs, np.full(len(obs), a)), dtype=np.float64).reshape(-1)
                  for a in range(probs.shape[1])], axis=1)  # (n, A)
    return (probs * q).sum(axis=1)
