"""How well a reward separates a good policy from a bad one: the paper's reward-selection measures.

Input: FQE's per-initial-state values of pi+ and pi- under one reward, ``good`` (n_g,) and
``bad`` (n_b,). Both are standardized **together** (pooled mean and sd), so the difference of
their means survives; standardizing each separately sets both means to 0, which is what the
paper's Lunar Lander table (means of about 1e-16) shows. On the standardized values:

- ``mean_good``, ``mean_bad`` and ``mean_difference = mean_good - mean_bad`` (the paper's
  Delta V_OPE), with a percentile-bootstrap interval over initial states;
- ``kl`` = KL(good || bad) (``scipy.stats.entropy``) and ``js`` = Jensen-Shannon divergence
  (natural log, so 0 <= JS <= log 2; the square of ``scipy.spatial.distance.jensenshannon``), both
  of the two distributions discretized on a shared support:
  ``histogram``: shared bins over the pooled range, each bin's count plus ``smoothing``
  (additive smoothing, so no bin is empty and KL stays finite); or ``kde``: Gaussian kernel
  densities (``scipy.stats.gaussian_kde``, Scott's bandwidth per distribution) on a shared grid over
  the pooled range +- 3 bandwidths, floored at 1e-12 per grid point and renormalized;
- ``cohens_d``: difference of the raw means over the pooled sd (ddof 1); unchanged by the
  standardization. None (``null`` in ``result.json``) where it is undefined: fewer than 3
  values in all, or a pooled sd of 0.

Whether ``good`` and ``bad`` are paired (both policies valued at the same initial states, so
resampled together) is the caller's to say (``paired``), never guessed from their sizes.

KL and JS are invariant under the shared affine map of pooled standardization (but not under
separate standardization), so they equal the divergences of the raw value distributions.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats
from scipy.spatial.distance import jensenshannon

from rlformulate.ope.bootstrap import Estimate, percentile_bootstrap

_KDE_FLOOR = 1e-12


def _as_1d(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("a value distribution needs at least one sample")
    return x


def pooled_standardize(good, bad) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Standardize both samples with the mean and sd (ddof 0) of their union.

    Returns (z_good (n_g,), z_bad (n_b,), pooled mean, pooled sd). A pooled sd of 0 (every
    value equal) leaves the values centred but unscaled (all zeros).
    """
    g, b = _as_1d(good), _as_1d(bad)
    pooled = np.concatenate([g, b])
    mu, sd = float(pooled.mean()), float(pooled.std())
    scale = sd if sd > 0 else 1.0
    return (g - mu) / scale, (b - mu) / scale, mu, sd


def kl_divergence(p, q) -> float:
    """KL(p || q) = sum_i p_i log(p_i / q_i) of two discrete distributions (natural log; ``scipy.stats.entropy``).

    ``p`` and ``q`` (k,) are normalized here. Terms with p_i = 0 contribute 0; a q_i = 0 where
    p_i > 0 gives inf.
    """
    return float(stats.entropy(p, q))


def js_divergence(p, q) -> float:
    """JS(p, q) = KL(p || m) / 2 + KL(q || m) / 2 with m = (p + q) / 2; symmetric, in [0, log 2].

    ``scipy.spatial.distance.jensenshannon`` gives the Jensen-Shannon *distance*, the square root of
    this divergence, in the natural log by default (``base=None``).
    """
    return float(jensenshannon(p, q) ** 2)


def gaussian_kl(m1: float, s1: float, m2: float, s2: float) -> float:
    """Closed form KL(N(m1, s1^2) || N(m2, s2^2)) = log(s2/s1) + (s1^2 + (m1-m2)^2) / (2 s2^2) - 1/2."""
    return float(np.log(s2 / s1) + (s1**2 + (m1 - m2) ** 2) / (2 * s2**2) - 0.5)


def cohens_d(good, bad) -> float | None:
    """(mean_g - mean_b) / s_pooled, s_pooled^2 = ((n_g-1) s_g^2 + (n_b-1) s_b^2) / (n_g + n_b - 2).

    None when it is undefined: fewer than 3 values in all (no degree of freedom), or s_pooled = 0
    (each sample constant), where the ratio would be 0/0 or +-inf.
    """
    g, b = _as_1d(good), _as_1d(bad)
    dof = g.size + b.size - 2
    if dof <= 0:
        return None
    var = ((g.size - 1) * (g.var(ddof=1) if g.size > 1 else 0.0)
           + (b.size - 1) * (b.var(ddof=1) if b.size > 1 else 0.0)) / dof
    if not var > 0:
        return None
    return float(g.mean() - b.mean()) / float(np.sqrt(var))


def histogram_distributions(zg, zb, n_bins: int = 20, smoothing: float = 0.5):
    """Both samples binned on shared edges over their pooled range, plus ``smoothing`` per bin.

    Returns (p (n_bins,), q (n_bins,), edges (n_bins + 1,)); p and q sum to 1.
    """
    zg, zb = _as_1d(zg), _as_1d(zb)
    lo, hi = float(min(zg.min(), zb.min())), float(max(zg.max(), zb.max()))
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    edges = np.linspace(lo, hi, n_bins + 1)
    cg = np.histogram(zg, bins=edges)[0] + smoothing
    cb = np.histogram(zb, bins=edges)[0] + smoothing
    return cg / cg.sum(), cb / cb.sum(), edges


def _scott_bandwidth(x: np.ndarray) -> float:
    sd = float(x.std(ddof=1)) if x.size > 1 else 0.0
    return max(sd * x.size ** (-1 / 5), 1e-3)


def kde_distributions(zg, zb, grid_points: int = 512):
    """Gaussian KDEs of both samples on one shared grid, as probability masses (``scipy.stats.gaussian_kde``).

    Each sample's bandwidth is Scott's, sd (ddof 1) * n^(-1/5), floored at 1e-3 (``bw_method`` is that
    bandwidth over the sample's sd, gaussian_kde's factor). A sample without spread (one value, or all
    equal), which gaussian_kde refuses, is one kernel of the floor's width at its value.
    Returns (p (grid_points,), q (grid_points,), grid (grid_points,)); p and q sum to 1.
    """
    zg, zb = _as_1d(zg), _as_1d(zb)
    hg, hb = _scott_bandwidth(zg), _scott_bandwidth(zb)
    pad = 3 * max(hg, hb)
    grid = np.linspace(min(zg.min(), zb.min()) - pad, max(zg.max(), zb.max()) + pad, grid_points)

    def masses(x: np.ndarray, h: float) -> np.ndarray:
        sd = float(x.std(ddof=1)) if x.size > 1 else 0.0
        dens = stats.gaussian_kde(x, bw_method=h / sd)(grid) if sd > 0 else stats.norm.pdf(grid, x[0], h)
        dens = dens / dens.sum()
        dens = np.maximum(dens, _KDE_FLOOR)
        return dens / dens.sum()

    return masses(zg, hg), masses(zb, hb), grid


def bootstrap_mean_difference(
    good, bad, *, paired: bool, n_resamples: int = 2000, confidence: float = 0.95, seed: int = 0
) -> Estimate:
    """Pooled-standardized mean difference with a percentile-bootstrap interval (``rlformulate.ope.bootstrap``).

    Each resample draws initial states with replacement and standardizes again. ``paired``:
    ``good[i]`` and ``bad[i]`` belong to the same initial state (both policies valued there), so
    they are resampled together, and the sizes must agree; unpaired samples are resampled each
    on its own, whatever their sizes.
    """
    g, b = _as_1d(good), _as_1d(bad)
    if paired and g.size != b.size:
        raise ValueError(f"paired samples need equal sizes; got {g.size} good and {b.size} bad values")
    zg, zb, _, _ = pooled_standardize(g, b)
    low, high = percentile_bootstrap((g, b), _standardized_difference, paired=paired, n_resamples=n_resamples,
                                     confidence=confidence, seed=seed)
    return Estimate(float(zg.mean() - zb.mean()), low, high)


def _standardized_difference(rg: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """(mean_g - mean_b) / pooled sd (ddof 0; 1 where it is 0) of each resample: (R, n_g), (R, n_b) -> (R,)."""
    sd = np.concatenate([rg, rb], axis=1).std(axis=1)
    return (rg.mean(axis=1) - rb.mean(axis=1)) / np.where(sd > 0, sd, 1.0)


@dataclass(frozen=True)
class Separation:
    mean_good: float  # standardized (pooled) mean of pi+'s values
    mean_bad: float
    mean_difference: float  # mean_good - mean_bad
    mean_difference_ci_low: float
    mean_difference_ci_high: float
    js: float
    kl: float  # KL(good || bad)
    cohens_d: float | None  # None where undefined (see ``cohens_d``)
    estimator: str
    pooled_mean: float  # of the raw values
    pooled_sd: float
    n_good: int
    n_bad: int

    def to_dict(self) -> dict:
        return asdict(self)


def separation(
    good,  # (n_g,) values of pi+ (e.g. FQE's V(s0) per initial state)
    bad,  # (n_b,) values of pi-
    *,
    paired: bool,  # good[i] and bad[i] are values at the same initial state (so n_g == n_b)
    estimator: str = "histogram",
    n_bins: int = 20,
    smoothing: float = 0.5,
    grid_points: int = 512,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Separation:
    """Every separation measure of two value distributions, after pooled standardization."""
    g, b = _as_1d(good), _as_1d(bad)
    zg, zb, mu, sd = pooled_standardize(g, b)
    if estimator == "histogram":
        p, q, _ = histogram_distributions(zg, zb, n_bins, smoothing)
    elif estimator == "kde":
        p, q, _ = kde_distributions(zg, zb, grid_points)
    else:
        raise ValueError(f"unknown divergence estimator {estimator!r}; expected 'histogram' or 'kde'")
    diff = bootstrap_mean_difference(g, b, paired=paired, n_resamples=n_resamples, confidence=confidence, seed=seed)
    return Separation(
        mean_good=float(zg.mean()), mean_bad=float(zb.mean()), mean_difference=diff.value,
        mean_difference_ci_low=diff.ci_low, mean_difference_ci_high=diff.ci_high,
        js=js_divergence(p, q), kl=kl_divergence(p, q), cohens_d=cohens_d(g, b),
        estimator=estimator, pooled_mean=mu, pooled_sd=sd, n_good=int(g.size), n_bad=int(b.size),
    )
