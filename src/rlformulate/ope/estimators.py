"""Off-policy estimators of J(pi) = E[sum_t gamma^t r_t] behind one interface.

Every estimator is a subclass of :class:`Estimator`, registered by name, and called the same
way::

    est = get_estimator("wdr", clip=None)
    result = est.estimate(batch, policy, gamma, q_model=FQEQModel(fqe))
    result.value, result.ess, result.per_episode

Notation (per episode, t = 0..T-1): rho_t = pi(a_t|s_t) / mu(a_t|s_t), the cumulative weight
w_t = prod_{k<=t} rho_k (w_{-1} = 1), the episode's weight W = w_{T-1} and discounted return
G = sum_t gamma^t r_t. ``q_model`` gives Q(s, a); V(s) = sum_a pi(a|s) Q(s, a). Episodes of
different lengths are padded after their end with an absorbing state (reward 0, rho = 1,
Q = V = 0), which is what the per-time-step normalisations of WPDIS and WDR use. The
estimators estimate the value over the logged horizon: a time-limited episode contributes its
observed steps only.

Adding an estimator is one subclass with a ``_terms`` method and one
``@register_estimator("name")`` line; :mod:`rlformulate.ope.intervals` then bootstraps it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.targets import TargetPolicy
from rlformulate.ope.terms import (
    EpisodeTerms,
    MeanTerms,
    RatioTerms,
    effective_sample_size,
    per_decision_weights,
)


@runtime_checkable
class QModel(Protocol):
    def q_values(self, observations: np.ndarray) -> np.ndarray:
        """Q(s, .) for the target policy: (N, D) -> (N, A)."""
        ...


@dataclass(frozen=True, eq=False)
class EstimatorResult:
    name: str
    value: float
    per_episode: np.ndarray | None  # (E,) each episode's contribution; their mean is ``value``
    ess: float | None  # (sum W)^2 / sum W^2 of the trajectory weights; None for DM
    max_weight: float | None  # largest trajectory weight W (after clipping); None for DM
    n_episodes: int

    def to_dict(self) -> dict:
        return {"name": self.name, "value": self.value, "ess": self.ess,
                "max_weight": self.max_weight, "n_episodes": self.n_episodes}


class _Quantities:
    """Arrays shared by the estimators, on the padded (E, T_max) grid, computed on first use."""

    def __init__(self, batch: EpisodeBatch, policy: TargetPolicy, gamma: float,
                 q_model: QModel | None, clip: float | None):
        self.batch, self.policy, self.gamma, self.q_model, self.clip = batch, policy, gamma, q_model, clip

    @cached_property
    def target_probs(self) -> np.ndarray:  # (N, A)
        p = np.asarray(self.policy.action_probs(self.batch.observations), dtype=np.float64)
        shape = (self.batch.n_steps, self.batch.action_size)
        if p.shape != shape:
            raise ValueError(f"target policy action_probs returned shape {p.shape}, expected {shape} "
                             "(rows = steps, columns = actions)")
        if np.any(p < 0) or not np.allclose(p.sum(axis=1), 1.0, atol=1e-6):
            row = int(np.flatnonzero((p < 0).any(axis=1) | ~np.isclose(p.sum(axis=1), 1.0, atol=1e-6))[0])
            raise ValueError(f"target policy action_probs, row {row}: {p[row]} is not a distribution")
        return p

    @cached_property
    def w(self) -> np.ndarray:  # (E, T) cumulative weights w_t
        return per_decision_weights(self.batch, self.target_probs, self.clip)

    @cached_property
    def w_prev(self) -> np.ndarray:  # (E, T) w_{t-1}, w_{-1} = 1
        return np.hstack([np.ones((self.batch.n_episodes, 1)), self.w[:, :-1]])

    @property
    def trajectory_weights(self) -> np.ndarray:  # (E,) W
        return self.w[:, -1]

    @cached_property
    def discount(self) -> np.ndarray:  # (T,) gamma^t
        return self.gamma ** np.arange(self.batch.max_length, dtype=np.float64)

    @cached_property
    def rewards(self) -> np.ndarray:  # (E, T)
        return self.batch.pad(self.batch.rewards)

    @cached_property
    def returns(self) -> np.ndarray:  # (E,) G
        return self.rewards @ self.discount

    @cached_property
    def q_all(self) -> np.ndarray:  # (N, A)
        q = np.asarray(self.q_model.q_values(self.batch.observations), dtype=np.float64)
        shape = (self.batch.n_steps, self.batch.action_size)
        if q.shape != shape:
            raise ValueError(f"q_model.q_values returned shape {q.shape}, expected {shape}")
        return q

    @cached_property
    def q_logged(self) -> np.ndarray:  # (E, T) Q(s_t, a_t)
        return self.batch.pad(self.q_all[np.arange(self.batch.n_steps), self.batch.actions])

    @cached_property
    def v(self) -> np.ndarray:  # (E, T) V(s_t) = sum_a pi(a|s_t) Q(s_t, a)
        return self.batch.pad(np.sum(self.target_probs * self.q_all, axis=1))


class Estimator(ABC):
    """Base class: ``estimate(batch, policy, gamma, q_model=None) -> EstimatorResult``.

    ``clip`` truncates the cumulative importance weights at ``clip`` (None: no clipping); it
    trades bias for variance and has no effect on DM.
    """

    name: ClassVar[str] = ""
    needs_q_model: ClassVar[bool] = False
    importance_weighted: ClassVar[bool] = True

    def __init__(self, clip: float | None = None):
        if clip is not None and not clip > 0:
            raise ValueError(f"clip must be positive or None, got {clip}")
        self.clip = clip

    def __repr__(self) -> str:
        return f"{type(self).__name__}(clip={self.clip})"

    def terms(self, batch: EpisodeBatch, policy: TargetPolicy, gamma: float,
              q_model: QModel | None = None) -> tuple[EpisodeTerms, _Quantities]:
        """The estimator's per-episode terms (see :mod:`rlformulate.ope.terms`)."""
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        if self.needs_q_model and q_model is None:
            raise ValueError(f"estimator {self.name!r} needs a q_model with q_values(obs) -> (N, A), "
                             "e.g. FQEQModel(fitted DiscreteFQE)")
        x = _Quantities(batch, policy, gamma, q_model, self.clip)
        return self._terms(x), x

    def estimate(self, batch: EpisodeBatch, policy: TargetPolicy, gamma: float,
                 q_model: QModel | None = None) -> EstimatorResult:
        terms, x = self.terms(batch, policy, gamma, q_model)
        value = float(terms.values(np.ones((1, batch.n_episodes)))[0])
        ess = max_w = None
        if self.importance_weighted:
            ess = effective_sample_size(x.trajectory_weights)
            max_w = float(x.trajectory_weights.max())
        return EstimatorResult(self.name, value, terms.contributions(), ess, max_w, batch.n_episodes)

    @abstractmethod
    def _terms(self, x: _Quantities) -> EpisodeTerms: ...


_REGISTRY: dict[str, type[Estimator]] = {}


def register_estimator(name: str):
    """Class decorator: make ``cls`` available as ``get_estimator(name)``."""

    def register(cls: type[Estimator]) -> type[Estimator]:
        if name in _REGISTRY:
            raise ValueError(f"estimator name {name!r} is already registered by {_REGISTRY[name].__name__}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return register


def get_estimator(name: str, **params) -> Estimator:
    """A new estimator by registered name; ``params`` go to its constructor (e.g. ``clip``)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown estimator {name!r}; known: {', '.join(estimator_names())}")
    return _REGISTRY[name](**params)


def estimator_names() -> list[str]:
    return list(_REGISTRY)


@register_estimator("dm")
class DirectMethod(Estimator):
    """Direct method: (1/n) sum_e V(s_0^e), V from the Q model (e.g. FQE).

    DM with fitted Q evaluation is Le, Voloshin & Yue (2019), "Batch Policy Learning under
    Constraints", ICML. No importance weights: low variance, biased by the Q model's error.
    """

    needs_q_model = True
    importance_weighted = False

    def _terms(self, x: _Quantities) -> EpisodeTerms:
        return MeanTerms(x.v[:, 0])


@register_estimator("is")
class TrajectoryIS(Estimator):
    """Trajectory-wise importance sampling: (1/n) sum_e W_e G_e.

    Precup, Sutton & Singh (2000), "Eligibility Traces for Off-Policy Policy Evaluation", ICML.
    Unbiased when mu is right and pi << mu; variance grows exponentially with the horizon.
    """

    def _terms(self, x: _Quantities) -> EpisodeTerms:
        return MeanTerms(x.trajectory_weights * x.returns)


@register_estimator("pdis")
class PerDecisionIS(Estimator):
    """Per-decision importance sampling: (1/n) sum_e sum_t gamma^t w_t r_t.

    Precup, Sutton & Singh (2000). Unbiased; a reward is weighted only by the ratios of the
    actions before it, so variance is lower than trajectory-wise IS.
    """

    def _terms(self, x: _Quantities) -> EpisodeTerms:
        return MeanTerms((x.w * x.rewards) @ x.discount)


@register_estimator("wis")
class WeightedIS(Estimator):
    """Weighted (self-normalised) IS: sum_e W_e G_e / sum_e W_e.

    Precup, Sutton & Singh (2000); Mahmood, van Hasselt & Sutton (2014), "Weighted importance
    sampling for off-policy learning with linear function approximation", NeurIPS.
    Biased for finite n, consistent, and bounded by the range of the observed returns.
    """

    def _terms(self, x: _Quantities) -> EpisodeTerms:
        W = x.trajectory_weights[:, None]
        return RatioTerms(W * x.returns[:, None], W)


@register_estimator("wpdis")
class WeightedPDIS(Estimator):
    """Weighted per-decision IS: sum_t gamma^t (sum_e w_{e,t} r_{e,t}) / (sum_e w_{e,t}).

    Precup, Sutton & Singh (2000); Thomas (2015), "Safe Reinforcement Learning", PhD thesis,
    UMass Amherst. Normalised per time step across episodes (ended episodes keep their final weight).
    """

    def _terms(self, x: _Quantities) -> EpisodeTerms:
        return RatioTerms(x.w * x.rewards * x.discount, x.w)


@register_estimator("dr")
class DoublyRobust(Estimator):
    """Doubly robust: (1/n) sum_e sum_t gamma^t [w_t (r_t - Q(s_t, a_t)) + w_{t-1} V(s_t)].

    Jiang & Li (2016), "Doubly Robust Off-policy Value Evaluation for Reinforcement Learning",
    ICML, in the per-decision form of Thomas & Brunskill (2016), "Data-Efficient Off-Policy
    Policy Evaluation for Reinforcement Learning", ICML. Unbiased for any Q model
    when mu is right; with the exact Q it removes the variance due to the actions, and with
    deterministic transitions and rewards it is exact on every dataset.
    """

    needs_q_model = True

    def _terms(self, x: _Quantities) -> EpisodeTerms:
        return MeanTerms((x.w * (x.rewards - x.q_logged) + x.w_prev * x.v) @ x.discount)


@register_estimator("wdr")
class WeightedDoublyRobust(Estimator):
    """Weighted doubly robust: DR with w_t / n replaced by w_t / sum_e w_{e,t}.

    Thomas & Brunskill (2016): sum_t gamma^t [sum_e w_{e,t} (r - Q) / sum_e w_{e,t}
    + sum_e w_{e,t-1} V / sum_e w_{e,t-1}]. Biased for finite n, consistent, usually the
    lowest-error member of the family.
    """

    needs_q_model = True

    def _terms(self, x: _Quantities) -> EpisodeTerms:
        num = np.hstack([x.w * (x.rewards - x.q_logged) * x.discount, x.w_prev * x.v * x.discount])
        return RatioTerms(num, np.hstack([x.w, x.w_prev]))
