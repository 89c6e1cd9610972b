"""Paired bootstrap replicates: the same indices for every candidate, from the study seed alone."""

import numpy as np
import pytest

from rlformulate.evaluation.selection import p_best
from rlformulate.ope.bootstrap import bootstrap_mean
from rlformulate.ope.replicates import PairedReplicates, paired_replicates


def test_one_fit_gives_bootstrap_means_own_resamples_and_interval():
    x = np.random.default_rng(3).normal(2.0, 1.0, size=37)
    r = paired_replicates(x[None, :], 500, seed=11)
    idx = np.random.default_rng(11).integers(0, 37, size=(500, 37))  # bootstrap_mean's draws with that seed
    np.testing.assert_allclose(r.values, x[idx].mean(axis=1), rtol=0, atol=1e-12)
    e = bootstrap_mean(x, n_resamples=500, confidence=0.9, seed=11)
    assert np.quantile(r.values, [0.05, 0.95]).tolist() == pytest.approx([e.ci_low, e.ci_high], abs=1e-12)
    assert r.scheme() == (11, 1, 37, 500)


def test_the_same_indices_for_every_candidate():
    f = np.random.default_rng(0).normal(size=(3, 20))  # K = 3 fits, n0 = 20 initial states
    shifted = paired_replicates(f + 1.0, 300, seed=5).values
    np.testing.assert_allclose(shifted, np.array(paired_replicates(f, 300, seed=5).values) + 1.0, atol=1e-12)
    assert p_best([paired_replicates(f + 1e-3, 300, 5).values, paired_replicates(f, 300, 5).values]).tolist() == [1, 0]
    assert paired_replicates(f, 300, seed=6).values != paired_replicates(f, 300, seed=5).values


def test_replicate_b_uses_fit_k_b_for_every_candidate():
    """A's fits are 0 and 10 everywhere, B's 5: A is best exactly in the replicates that draw fit 1."""
    n0, b, seed = 4, 400, 2
    a = paired_replicates(np.array([[0.0] * n0, [10.0] * n0]), b, seed)
    flat = paired_replicates(np.full((2, n0), 5.0), b, seed)
    rng = np.random.default_rng(seed)
    rng.integers(0, n0, size=(b, n0))  # the initial-state resamples come first
    fit = rng.integers(0, 2, size=b)
    np.testing.assert_array_equal(a.values, 10.0 * fit)
    assert p_best([a.values, flat.values])[0] == pytest.approx(fit.mean())
    assert 0.4 < fit.mean() < 0.6


def test_round_trip_and_bad_shapes():
    r = paired_replicates(np.ones((2, 3)), 100, seed=0)
    assert PairedReplicates.from_dict(r.to_dict()) == r and r.values == [1.0] * 100
    with pytest.raises(ValueError, match=r"\(K, n0\)"):
        paired_replicates(np.ones(3), 10, 0)
    with pytest.raises(ValueError, match="at least 1"):
        paired_replicates(np.ones((1, 3)), 0, 0)
