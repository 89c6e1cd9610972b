"""How good is an OPE estimator? Its estimates against the true values over a set of policies.

Given, for n policies, an estimator's estimates v_hat (n,) and the true values v (n,) — for
the estimators here, the *discounted* return of the greedy policy measured by rollouts:

- ``spearman``: Spearman's rank correlation of v_hat and v (``scipy.stats.spearmanr``);
- ``kendall``: Kendall's tau-b (``scipy.stats.kendalltau``, ties handled);
  both are None for fewer than two policies, constant inputs or a NaN (``spearman``, ``kendall``:
  the one guard, which the seed sweep's Spearman uses too);
- ``regret_at_1``: v[best by truth] - v[argmax v_hat], 0 when the estimator's top pick is a
  truly best policy (Paine et al. 2020, "Hyperparameter Selection for Offline RL"; Fu et al.
  2021, "Benchmarks for Deep Off-Policy Evaluation", ICLR);
- ``mean_abs_error``: mean |v_hat - v|;
- ``mean_rel_error``: mean |v_hat - v| / max(|v|, floor). The floor (default 1 unit of return)
  guards against a true value near 0, where the relative error is meaningless.

and DOPE's metrics (Fu et al. 2021) beside them:

- ``normalized_regret_at_1`` and ``normalized_regret_at_5``: (v_best - v_picked) / (v_best - v_worst),
  where v_picked is the best true value among the estimator's top k policies (k = 1, 5; all of them
  when there are fewer than k), so 0 is a perfect pick and 1 the worst policy; 0 when every
  policy has the same true value (any pick is a best one);
- ``coverage``: the share of policies whose interval [ci_low, ci_high] holds the true value, with
  ``n_covered`` the count; None when no intervals are given.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

METRICS = ("spearman", "kendall", "regret_at_1", "mean_abs_error", "mean_rel_error")
DOPE_METRICS = ("normalized_regret_at_1", "normalized_regret_at_5", "coverage")  # Fu et al. 2021, beside METRICS


@dataclass(frozen=True)
class EstimatorQuality:
    spearman: float | None
    kendall: float | None
    regret_at_1: float
    mean_abs_error: float
    mean_rel_error: float
    n_policies: int
    top_pick: str  # the policy the estimator ranks first
    true_best: str  # the policy with the highest true value
    normalized_regret_at_1: float = 0.0
    normalized_regret_at_5: float = 0.0
    coverage: float | None = None  # share of the policies whose interval holds the truth
    n_covered: int | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _correlation(fn, x, y) -> float | None:
    """``fn(x, y)``'s statistic, or None where a rank correlation is undefined (the guard of both below)."""
    x, y = np.asarray(x, dtype=np.float64).reshape(-1), np.asarray(y, dtype=np.float64).reshape(-1)
    if len(x) < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    value = float(fn(x, y)[0])
    return value if math.isfinite(value) else None


def normalized_regret_at_k(
    estimates,  # (n,) the estimator's values of the policies
    truths,  # (n,) their true values
    k: int = 1,
) -> float:
    """DOPE's normalized regret@k: (v_best - max of v over the estimator's top k) / (v_best - v_worst).

    The top k are the k highest estimates, ties broken by the order given (so k = 1 picks what
    ``np.argmax`` picks, as ``regret_at_1`` does). 0 when every true value is the same.
    """
    est = np.asarray(estimates, dtype=np.float64).reshape(-1)
    gt = np.asarray(truths, dtype=np.float64).reshape(-1)
    if len(est) != len(gt) or len(est) == 0:
        raise ValueError(f"estimates and truths need the same positive length; got {len(est)} and {len(gt)}")
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    top = np.argsort(-est, kind="stable")[:k]
    spread = float(gt.max() - gt.min())
    return 0.0 if spread == 0.0 else float(gt.max() - gt[top].max()) / spread


def interval_coverage(
    ci_low,  # (n,) lower ends of the estimator's intervals
    ci_high,  # (n,) upper ends
    truths,  # (n,) the true values
) -> tuple[float, int]:
    """(share, count) of the policies whose interval [ci_low, ci_high] holds the true value (ends included)."""
    lo, hi, gt = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (ci_low, ci_high, truths))
    if not len(lo) == len(hi) == len(gt) or len(gt) == 0:
        raise ValueError(f"ci_low, ci_high and truths need the same positive length; got {len(lo)}, {len(hi)}, {len(gt)}")
    held = int(np.sum((lo <= gt) & (gt <= hi)))
    return held / len(gt), held


def spearman(x, y) -> float | None:
    """Spearman's rank correlation of x and y (n,) (``scipy.stats.spearmanr``), ties averaged.

    None where it is undefined: fewer than 2 values, no variance on either side (every value equal),
    or a non-finite result (a NaN among the values).
    """
    from scipy import stats

    return _correlation(stats.spearmanr, x, y)


def kendall(x, y) -> float | None:
    """Kendall's tau-b of x and y (n,) (``scipy.stats.kendalltau``); None where ``spearman`` is."""
    from scipy import stats

    return _correlation(stats.kendalltau, x, y)


def estimator_quality(
    estimates,  # (n,) the estimator's values of the policies
    truths,  # (n,) their true values
    names: list[str] | None = None,  # (n,) policy names; default "0", "1", ...
    relative_error_floor: float = 1.0,
    ci_low=None,  # (n,) the estimates' interval ends, for ``coverage``; None: no coverage
    ci_high=None,  # (n,)
) -> EstimatorQuality:
    """The metrics of one estimator over n >= 1 policies (see the module docstring)."""
    est = np.asarray(estimates, dtype=np.float64).reshape(-1)
    gt = np.asarray(truths, dtype=np.float64).reshape(-1)
    if len(est) != len(gt) or len(est) == 0:
        raise ValueError(f"estimates and truths need the same positive length; got {len(est)} and {len(gt)}")
    if not relative_error_floor > 0:
        raise ValueError(f"relative_error_floor must be positive, got {relative_error_floor}")
    names = list(names) if names is not None else [str(i) for i in range(len(est))]
    pick, best = int(np.argmax(est)), int(np.argmax(gt))
    err = np.abs(est - gt)
    covered = interval_coverage(ci_low, ci_high, gt) if ci_low is not None and ci_high is not None else (None, None)
    return EstimatorQuality(
        spearman=spearman(est, gt),
        kendall=kendall(est, gt),
        regret_at_1=float(gt[best] - gt[pick]),
        mean_abs_error=float(err.mean()),
        mean_rel_error=float(np.mean(err / np.maximum(np.abs(gt), relative_error_floor))),
        n_policies=len(est),
        top_pick=names[pick],
        true_best=names[best],
        normalized_regret_at_1=normalized_regret_at_k(est, gt, 1),
        normalized_regret_at_5=normalized_regret_at_k(est, gt, 5),
        coverage=covered[0],
        n_covered=covered[1],
    )
