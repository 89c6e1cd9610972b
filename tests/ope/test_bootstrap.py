import numpy as np
import pytest

from rlformulate.ope.bootstrap import bootstrap_mean


def test_interval_brackets_the_mean_and_is_reproducible():
    x = np.random.default_rng(0).normal(5.0, 2.0, size=400)
    e = bootstrap_mean(x, seed=1)
    assert e.ci_low < e.value < e.ci_high
    assert e.value == x.mean()
    # width close to the normal-theory interval 2 * 1.96 * sd / sqrt(n)
    assert abs((e.ci_high - e.ci_low) - 2 * 1.96 * x.std() / 20) < 0.05
    assert bootstrap_mean(x, seed=1) == e


def test_constant_samples_give_a_zero_width_interval():
    e = bootstrap_mean(np.full(10, 3.0))
    assert (e.value, e.ci_low, e.ci_high) == (3.0, 3.0, 3.0)


def test_coverage_is_near_nominal():
    rng = np.random.default_rng(2)
    covered = 0
    for i in range(300):
        e = bootstrap_mean(rng.normal(0.0, 1.0, size=100), n_resamples=500, seed=i)
        covered += e.ci_low < 0.0 < e.ci_high
    assert 0.90 <= covered / 300 <= 0.98


def test_ensemble_interval_is_the_plain_bootstrap_for_one_fit_and_holds_the_fits_spread():
    from rlformulate.ope.bootstrap import bootstrap_ensemble_mean, bootstrap_mean

    rng = np.random.default_rng(0)
    x = rng.normal(10.0, 1.0, size=200)
    assert bootstrap_ensemble_mean(x[None, :], 2000, 0.9, seed=3) == bootstrap_mean(x, 2000, 0.9, seed=3)
    offsets = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])  # five fits that disagree by a constant
    fits = x[None, :] + offsets[:, None]
    est = bootstrap_ensemble_mean(fits, 4000, 0.9, seed=3)
    one = bootstrap_mean(x, 4000, 0.9, seed=3)
    assert est.value == pytest.approx(x.mean())
    assert est.ci_high - est.ci_low > 3.0 > 5 * (one.ci_high - one.ci_low)  # the fits' spread dominates
    # Student-t with ~K - 1 = 4 degrees of freedom: t_{4, 0.95} = 2.132, s_fit = sd(offsets) = sqrt(2.5)
    half = 2.132 * np.sqrt(2.5 + x.var(ddof=1) / 200)
    assert est.ci_low == pytest.approx(x.mean() - half, abs=0.01) and est.ci_high == pytest.approx(x.mean() + half, abs=0.01)


def test_ensemble_interval_of_identical_fits_is_the_units_t_interval():
    from rlformulate.ope.bootstrap import bootstrap_ensemble_mean

    x = np.random.default_rng(1).normal(0.0, 1.0, size=50)
    est = bootstrap_ensemble_mean(np.stack([x, x, x]), confidence=0.9)
    half = 1.677 * x.std(ddof=1) / np.sqrt(50)  # no spread between fits: t with n - 1 = 49 degrees of freedom
    assert (est.ci_high - est.value) == pytest.approx(half, rel=1e-3) and est.value == pytest.approx(x.mean())
