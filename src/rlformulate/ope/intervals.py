"""Confidence intervals for any registered estimator: percentile bootstrap over episodes.

Episodes, not steps, are the independent units, so resamples draw whole episodes with
replacement and recompute the estimator on each resample. Self-normalised estimators (WIS,
WPDIS, WDR) are re-normalised inside every resample, which a bootstrap of the mean of their
per-episode contributions would not do. Resamples are episode counts (B, E) applied to the
estimator's per-episode terms (:mod:`rlformulate.ope.terms`), so the policy and the Q model
are evaluated once and 1000 resamples cost a few matrix products.
"""

from __future__ import annotations

import numpy as np

from rlformulate.ope.bootstrap import Estimate, percentile_interval, resample_indices
from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.estimators import Estimator, QModel
from rlformulate.ope.targets import TargetPolicy


def resample_counts(n_episodes: int, n_resamples: int, seed: int = 0) -> np.ndarray:  # (B, E)
    """How many times each episode is drawn in each of ``n_resamples`` bootstrap resamples.

    The resamples of :func:`rlformulate.ope.bootstrap.resample_indices`, as
    :func:`rlformulate.ope.bootstrap.bootstrap_mean` draws them, so for a mean estimator both give the
    same resamples.
    """
    idx = resample_indices(np.random.default_rng(seed), n_episodes, n_resamples)
    flat = (idx + n_episodes * np.arange(n_resamples)[:, None]).ravel()
    return np.bincount(flat, minlength=n_resamples * n_episodes).reshape(n_resamples, n_episodes).astype(np.float64)


def bootstrap_estimator(
    estimator: Estimator,
    batch: EpisodeBatch,
    policy: TargetPolicy,
    gamma: float,
    q_model: QModel | None = None,
    n_resamples: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Estimate:
    """The estimate on ``batch`` with a percentile-bootstrap interval over episodes.

    Efron & Tibshirani (1993), "An Introduction to the Bootstrap"; for OPE over trajectories,
    Hanna, Stone & Niekum (2017), "Bootstrapping with Models: Confidence Intervals for
    Off-Policy Evaluation", AAMAS. The
    Q model is held fixed across resamples (it is not refitted).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be at least 1, got {n_resamples}")
    terms, _ = estimator.terms(batch, policy, gamma, q_model)
    value = float(terms.values(np.ones((1, batch.n_episodes)))[0])
    boot = terms.values(resample_counts(batch.n_episodes, n_resamples, seed))
    return Estimate(value, *percentile_interval(boot, confidence))
