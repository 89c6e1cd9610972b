"""Confidence intervals as a shared service: percentile bootstrap of a mean, and of an ensemble of fits."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats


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

    The value is the mean over fits and units. With K = 1 the interval is ``bootstrap_mean``'s
    (initial-state error only; ``n_resamples`` and ``seed`` are used only then). With K >= 2 fits,
    each fitted on its own bootstrap resample of the episodes, it is a Student-t interval

        mean +- t_{nu, (1 + confidence) / 2} * sqrt(s_fit^2 + s_unit^2 / n)

    where s_fit^2 is the variance (ddof 1) of the K fits' means, the bootstrap estimate of the
    fitting and data error of one fit, and s_unit^2 the units' variance within a fit (ddof 1,
    averaged over fits), the initial-state sampling error; nu is Welch-Satterthwaite's degrees of
    freedom, about K - 1 when the fits' spread dominates. The t quantile is what makes a small
    ensemble honest: the K fits' spread is an estimate from K - 1 degrees of freedom. (The earlier
    rule, a percentile interval of replicates cycling through the fits, covered 68% +- 6% at a
    nominal 90% with K = 5 on tests/mdp.py; this one 87% +- 4%: bench/fqe_coverage.py.)
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.size == 0:
        raise ValueError(f"bootstrap_ensemble_mean needs (K, n) values; got shape {v.shape}")
    k, n = v.shape
    if k == 1:
        return bootstrap_mean(v[0], n_resamples, confidence, seed)
    var_fit = float(np.var(v.mean(axis=1), ddof=1))
    var_unit = float(np.mean(np.var(v, axis=1, ddof=1))) / n if n > 1 else 0.0
    total = var_fit + var_unit
    if total == 0.0:
        return Estimate(float(v.mean()), float(v.mean()), float(v.mean()))
    df = total**2 / (var_fit**2 / (k - 1) + (var_unit**2 / (n - 1) if n > 1 else 0.0))
    half = float(stats.t.ppf(0.5 + confidence / 2.0, df)) * np.sqrt(total)
    return Estimate(float(v.mean()), float(v.mean() - half), float(v.mean() + half))
