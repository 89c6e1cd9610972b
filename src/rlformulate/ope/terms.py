"""What every estimator reduces to: per-episode terms, combined by episode counts.

Each estimator in :mod:`rlformulate.ope.estimators` is one of two shapes:

- a mean of per-episode values (IS, PDIS, DR, DM): :class:`MeanTerms`;
- a sum of ratios of episode sums (the self-normalised WIS, WPDIS, WDR): :class:`RatioTerms`.

Both evaluate under episode *counts* ``c`` (B, E): the estimate is ``c = 1`` and a bootstrap
resample is a multinomial count vector, so the point estimate and the bootstrap share one
piece of code, and self-normalised estimators are re-normalised inside every resample.

This module also holds the per-decision importance weights w_t = prod_{k<=t} pi(a_k|s_k) /
mu(a_k|s_k) on the padded (E, T_max) grid, and the effective sample size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlformulate.ope.episodes import EpisodeBatch


class ImportanceWeightOverflow(FloatingPointError):
    """A cumulative importance weight exceeded the float64 range."""


def per_decision_weights(
    batch: EpisodeBatch,
    target_probs: np.ndarray,  # (N, A) pi(. | s_t)
    clip: float | None = None,
) -> np.ndarray:  # (E, T_max)
    """Cumulative weights w[e, t] = prod_{k<=t} rho_k, rho_k = pi(a_k|s_k) / mu(a_k|s_k).

    After an episode's last step the weight is held at its final value (padding with an
    absorbing state whose ratio is 1), so ``w[:, -1]`` is each trajectory's weight. With
    ``clip``, weights are truncated: w_t <- min(w_t, clip) (Ionides 2008). Computed in log space.
    """
    pi = target_probs[np.arange(batch.n_steps), batch.actions]
    with np.errstate(divide="ignore"):
        log_rho = np.log(pi) - np.log(batch.behavior_probs)
    log_w = np.cumsum(batch.pad(log_rho, 0.0), axis=1)
    if clip is not None:
        log_w = np.minimum(log_w, np.log(clip))
    with np.errstate(over="ignore"):
        w = np.exp(log_w)
    if not np.all(np.isfinite(w)):
        e = int(np.flatnonzero(~np.all(np.isfinite(w), axis=1))[0])
        raise ImportanceWeightOverflow(
            f"episode {e}: its cumulative importance weight exceeds 1.8e308 (log weight "
            f"{log_w[e].max():.0f}); the target policy is far from the behaviour policy on this "
            "data. Pass clip=... to the estimator or use a softer target policy (larger epsilon)."
        )
    return w


def effective_sample_size(weights: np.ndarray) -> float:
    """(sum w)^2 / sum w^2 (Kong 1992): n for equal weights, 1 when one weight dominates."""
    w = np.asarray(weights, dtype=np.float64)
    sq = float(np.sum(w * w))
    return float(np.sum(w)) ** 2 / sq if sq > 0 else 0.0


def _resample_chunks(counts: np.ndarray, chunk: int = 256):
    for i in range(0, len(counts), chunk):
        yield counts[i:i + chunk]


@dataclass(frozen=True, eq=False)
class MeanTerms:
    """value = mean over episodes of ``per_episode`` (E,)."""

    per_episode: np.ndarray  # (E,)

    def values(self, counts: np.ndarray) -> np.ndarray:  # (B, E) -> (B,)
        return counts @ self.per_episode / counts.sum(axis=1)

    def contributions(self) -> np.ndarray:  # (E,), mean equals the estimate
        return self.per_episode


@dataclass(frozen=True, eq=False)
class RatioTerms:
    """value = sum_k (sum_e c_e num[e, k]) / (sum_e c_e den[e, k]), with 0 / 0 taken as 0."""

    num: np.ndarray  # (E, K)
    den: np.ndarray  # (E, K), non-negative

    def values(self, counts: np.ndarray) -> np.ndarray:  # (B, E) -> (B,)
        k = self.num.shape[1]
        both = np.hstack([self.num, self.den])
        out = []
        for c in _resample_chunks(counts):
            sums = c @ both  # (b, 2K)
            n, d = sums[:, :k], sums[:, k:]
            out.append(np.divide(n, d, out=np.zeros_like(n), where=d > 0).sum(axis=1))
        return np.concatenate(out)

    def contributions(self) -> np.ndarray:  # (E,), n * episode's share; mean equals the estimate
        d = self.den.sum(axis=0)
        share = np.divide(self.num, d, out=np.zeros_like(self.num), where=d > 0)
        return len(self.num) * share.sum(axis=1)


EpisodeTerms = MeanTerms | RatioTerms
