"""Confidence intervals as a shared service: the one home of our bootstrap resampling.

- ``resample_indices`` and ``percentile_interval``: the draw (units with replacement, one
  ``rng.integers`` call of shape (R, n)) and the two-sided percentile interval every bootstrap here uses;
- ``percentile_bootstrap``: the interval of any statistic of one or more samples, paired or not;
- ``bootstrap_mean``: the mean of per-unit values (initial states, episodes, ...) with its interval;
- ``bootstrap_episode_rows``: the rows of a resample of whole episodes, or of whole clusters of them
  (the FQE ensemble's fits);
- ``cluster_means``: per-unit values averaged within clusters (``ope.bootstrap.cluster``), so that the
  cluster is the unit the intervals resample;
- ``bootstrap_ensemble_mean``: a mean over K fits whose interval holds the fits' spread.

``scipy.stats.bootstrap(..., method="percentile")`` draws the very same resamples from the same
generator, but it is not used: it refuses a sample of one value (a one-episode dataset has one
initial state), and its interval ends (``scipy.stats.quantile``) differ from ``np.quantile``'s in the
last bit in about 40% of cases, which would change recorded intervals.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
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


def resample_indices(rng: np.random.Generator, n: int, n_resamples: int) -> np.ndarray:  # (R, n)
    """Indices of ``n_resamples`` bootstrap resamples of ``n`` units, each drawn with replacement."""
    return rng.integers(0, n, size=(n_resamples, n))


def percentile_interval(replicates: np.ndarray, confidence: float) -> tuple[float, float]:
    """The two-sided percentile interval of bootstrap replicates (R,) (Efron & Tibshirani 1993)."""
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(replicates, [alpha, 1.0 - alpha])
    return float(low), float(high)


def percentile_bootstrap(
    samples: Sequence[np.ndarray],  # k samples, (n_1,), ..., (n_k,)
    statistic: Callable[..., np.ndarray],  # k resampled samples (R, n_i) -> (R,) replicates
    *,
    paired: bool,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of ``statistic`` of ``samples`` (scipy.stats.bootstrap's interface).

    ``paired``: the samples' i-th values belong to one unit, so one set of indices resamples them all
    (their sizes must agree); otherwise each sample is resampled on its own, in order.
    """
    xs = [np.asarray(x, dtype=np.float64).reshape(-1) for x in samples]
    if not xs or any(x.size == 0 for x in xs):
        raise ValueError("a bootstrap needs at least one sample of at least one value")
    if paired and len({x.size for x in xs}) > 1:
        raise ValueError(f"paired samples need equal sizes; got sizes {[x.size for x in xs]}")
    rng = np.random.default_rng(seed)
    if paired:
        idx = resample_indices(rng, xs[0].size, n_resamples)
        resampled = [x[idx] for x in xs]
    else:
        resampled = [x[resample_indices(rng, x.size, n_resamples)] for x in xs]
    return percentile_interval(statistic(*resampled), confidence)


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
    low, high = percentile_bootstrap((x,), lambda r: r.mean(axis=1), paired=False, n_resamples=n_resamples,
                                     confidence=confidence, seed=seed)
    return Estimate(float(x.mean()), low, high)


def bootstrap_episode_rows(episodes: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rows of a bootstrap resample of whole episodes (drawn with replacement), episode after episode, (N',).

    ``episodes`` (N,) is each row's episode id; an episode's rows stay in their logged order. Labels that
    group several episodes (each row's participant, say) resample whole clusters of episodes the same way:
    the cluster bootstrap (Davison & Hinkley 1997, section 3.8), for data whose episodes are not independent.
    """
    ids, counts = np.unique(episodes, return_counts=True)
    order = np.argsort(episodes, kind="stable")  # rows grouped by episode, in their logged order
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    chosen = rng.integers(0, len(ids), size=len(ids))
    return np.concatenate([order[starts[i]:starts[i] + counts[i]] for i in chosen])


def cluster_means(values: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(K, n) per-unit values -> (K, G): the mean within each of the G clusters, in sorted label order.

    ``labels`` (n,) is each unit's cluster (the participant of each initial state). With the clusters as
    the units, ``bootstrap_ensemble_mean`` and ``paired_replicates`` resample clusters, not units.
    """
    v = np.asarray(values, dtype=np.float64)
    labels = np.asarray(labels).reshape(-1)
    if v.ndim != 2 or v.shape[1] != labels.size:
        raise ValueError(f"cluster_means needs (K, n) values and n labels; got {v.shape} and {labels.size}")
    _, group = np.unique(labels, return_inverse=True)
    sums = np.zeros((v.shape[0], group.max() + 1))
    np.add.at(sums, (slice(None), group), v)
    return sums / np.bincount(group)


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
