"""Paired bootstrap replicates of an ensemble mean: the raw material of P(best).

Candidates of one study are scored on the same logged initial states (FQE on the union space)
and, with ``ope.fqe.ensemble`` K > 1, by K fits whose episode resamples depend on the study's
seed and the fit's index only (``rlformulate.ope.fqe.fit.fit_fqe_ensemble``). Replicate b of
every candidate is therefore drawn with the *same* indices:

    value_b = mean_j fits[k_b, i_bj],   i_b ~ U{0..n0-1}^n0,   k_b ~ U{0..K-1}

where the initial-state resample i_b and the fit k_b come from the study seed alone, never from
the candidate. Replicate b of one candidate is comparable with replicate b of another, so the
share of replicates in which a candidate is highest is its probability of being best
(``rlformulate.evaluation.selection.p_best``).

With K = 1 the resamples are drawn by the same generator calls as
``rlformulate.ope.bootstrap.bootstrap_mean`` with that seed: the first ``n_replicates`` of its
resample means are these replicates.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class PairedReplicates:
    """B replicates of one candidate's ensemble mean, and what makes them paired with another's."""

    seed: int  # the study seed the indices came from
    n_fits: int  # K
    n_initial_states: int  # n0
    values: list[float]  # (B,) replicate means

    def scheme(self) -> tuple[int, int, int, int]:
        """Replicates with equal schemes were drawn with the same indices: (seed, K, n0, B)."""
        return self.seed, self.n_fits, self.n_initial_states, len(self.values)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PairedReplicates:
        return cls(int(d["seed"]), int(d["n_fits"]), int(d["n_initial_states"]), [float(v) for v in d["values"]])


def paired_replicates(
    fits: np.ndarray,  # (K, n0) V(s0) of K fits at the n0 logged initial states
    n_replicates: int,  # B
    seed: int,  # the study seed (never the candidate's)
) -> PairedReplicates:
    """B replicates of the mean of ``fits``, with indices drawn from ``seed`` alone (see the module docstring)."""
    v = np.asarray(fits, dtype=np.float64)
    if v.ndim != 2 or v.size == 0:
        raise ValueError(f"paired_replicates needs (K, n0) values; got shape {v.shape}")
    if n_replicates < 1:
        raise ValueError(f"n_replicates must be at least 1, got {n_replicates}")
    k, n0 = v.shape
    rng = np.random.default_rng(seed)
    states = rng.integers(0, n0, size=(n_replicates, n0))  # (B, n0), as bootstrap_mean draws them
    fit = rng.integers(0, k, size=n_replicates) if k > 1 else np.zeros(n_replicates, dtype=np.int64)  # (B,)
    values = v[fit[:, None], states].mean(axis=1)  # (B,)
    return PairedReplicates(int(seed), k, n0, values.tolist())
