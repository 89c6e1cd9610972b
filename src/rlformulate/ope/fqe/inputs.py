"""What FQE's Q-network reads: the union observations, standardized, with the step appended.

``ope.fqe.standardize`` z-scores every input column over the logged rows (d3rlpy's
``StandardObservationScaler`` does the same for an algorithm; here it is done outside d3rlpy, because
d3rlpy's FQE would hand the *scaled* next observations to the evaluated policy). MATB's inputs span
0/1 flags to tank levels of thousands, and without it a small column the value depends on, such as the
step, goes unused.

``ope.fqe.time_feature`` appends the logged step within the episode, so FQE fits Q(s, t, a). A session
with a schedule (MATB's OL-UL-OL-NL-UL-NL-OL blocks) makes the value of a state depend on where in the
session it is, which the task features do not say. The policies never see the step: ``FQEInputs.wrap``
hands them the union observations they were trained on.

On MATB's paper-scale data, FQE of the logged behaviour on its own episodes is 13.8% below their Monte
Carlo return with raw inputs, 1.6% below standardized and 0.0% with the step too; but off-policy the
trained candidates' errors then scatter from -39% to +11% (against -16% to -26% raw), so both options
are off in every shipped config (docs/results/fqe-trust.md, "MATB: the logged participants are not the
truth's").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class FQEInputs:
    mean: np.ndarray  # (D',) float32: subtracted from each FQE input column (0 when not standardized)
    scale: np.ndarray  # (D',) float32: then divided by (1 when not standardized)
    n_union: int  # D: the first D columns are the union observations, then the step when time_feature

    @property
    def identity(self) -> bool:
        return self.mean.size == self.n_union and not self.mean.any() and bool(np.all(self.scale == 1.0))

    def transform(self, observations: np.ndarray, steps: np.ndarray | None) -> np.ndarray:
        """(N, D) union observations (and their (N,) steps) -> (N, D') FQE inputs."""
        x = np.asarray(observations, dtype=np.float32)
        if self.mean.size > self.n_union:
            x = np.concatenate([x, np.asarray(steps, dtype=np.float32).reshape(-1, 1)], axis=1)
        return ((x - self.mean) / self.scale).astype(np.float32)

    def union_of(self, x):
        """FQE inputs (B, D') -> the union observations (B, D), numpy or torch."""
        if isinstance(x, torch.Tensor):
            mean, scale = torch.as_tensor(self.mean, device=x.device), torch.as_tensor(self.scale, device=x.device)
        else:
            x, mean, scale = np.asarray(x, dtype=np.float32), self.mean, self.scale
        return (x * scale + mean)[:, :self.n_union]

    def wrap(self, policy):
        """``policy`` (reads union observations) as FQE sees it, reading FQE inputs; itself when nothing changes."""
        return policy if self.identity else _InputsPolicy(policy, self)


def fqe_inputs(cfg, observations: np.ndarray, steps: np.ndarray) -> FQEInputs:
    """The inputs of ``cfg`` (an ``ope.fqe`` section) for these logged union observations (N, D) and steps (N,)."""
    x = np.asarray(observations, dtype=np.float32)
    d = x.shape[1]
    if cfg.time_feature:
        x = np.concatenate([x, np.asarray(steps, dtype=np.float32).reshape(-1, 1)], axis=1)
    if cfg.standardize:
        mean, sd = x.mean(axis=0, dtype=np.float64), x.std(axis=0, dtype=np.float64)
        scale = np.where(sd > 1e-6 * np.maximum(1.0, np.abs(mean)), sd, 1.0)  # a constant column is only centred
        return FQEInputs(mean.astype(np.float32), scale.astype(np.float32), d)
    return FQEInputs(np.zeros(x.shape[1], np.float32), np.ones(x.shape[1], np.float32), d)


class _InputsImpl:
    def __init__(self, policy, inputs: FQEInputs):
        self._policy, self._inputs = policy, inputs

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:
        return self._policy.impl.predict_best_action(self._inputs.union_of(x))


class _InputsPolicy:
    """A policy over the union observations, seen from FQE's inputs (``FQEInputs.wrap``)."""

    observation_scaler = None  # the inner policy applies its own

    def __init__(self, policy, inputs: FQEInputs):
        self.policy, self.inputs = policy, inputs
        self.impl = _InputsImpl(policy, inputs)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.policy.predict(self.inputs.union_of(x))

    def __getattr__(self, name: str):
        """``target_action_probs`` of a stochastic inner policy, seen from FQE's inputs."""
        policy = self.__dict__.get("policy")
        if name == "target_action_probs" and callable(getattr(policy, name, None)):
            return lambda x: policy.target_action_probs(self.__dict__["inputs"].union_of(x))
        raise AttributeError(name)


def fqe_view(cfg, policy, observations: np.ndarray, dataset):
    """(policy, inputs (N, D'), initial inputs (n0, D')) that FQE under ``cfg`` fits on, from the union observations."""
    steps = dataset.frame[dataset.schema.step].to_numpy()
    inputs = fqe_inputs(cfg, observations, steps)
    x = observations if inputs.identity else inputs.transform(observations, steps)
    return inputs.wrap(policy), x, x[dataset.initial_rows()]
