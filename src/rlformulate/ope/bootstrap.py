"""Confidence intervals as a shared service: percentile bootstrap of a mean."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Estimate:
    value: float
    ci_low: float
    ci_high: float

    def to_dict(self) -> dict:
        return asdict(self)


def bootstrap_mean(
    samples: np.ndarray,  # (n,) per-unit values (initial states, episodes, ...)
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Estimate:
    """Mean of ``samples`` with a percentile-bootstrap interval (Efron & Tibshirani 1993)."""
    x = np.asarray(samples, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("bootstrap_mean needs at least one sample")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_resamples, x.size))
    means = x[idx].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return Estimate(float(x.mean()), float(low), float(high))


def bootstrap_ensemble_mean(
    values: np.ndarray,  # (K, n) per-unit values of K fits (e.g. V(s0) of K FQE fits on resampled data)
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Estimate:
    """A mean whose interval holds both the fits' own error and the units' sampling error.

    Each of the ``n_resamples`` replicates takes one fit (cycling through the K fits, each fitted on
    its own bootstrap resample of the episodes) and a bootstrap resample of the units, and averages
    that fit's values over them; the interval is the percentile interval of the replicates and the
    value the mean over fits and units. With K = 1 it is ``bootstrap_mean``: initial-state error only.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.size == 0:
        raise ValueError(f"bootstrap_ensemble_mean needs (K, n) values; got shape {v.shape}")
    k, n = v.shape
    rng = np.random.default_rng(seed)
    fit = np.arange(n_resamples) % k
    idx = rng.integers(0, n, size=(n_resamples, n))
    means = v[fit[:, None], idx].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return Estimate(float(v.mean()), float(low), float(high))
