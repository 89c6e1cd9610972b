import numpy as np
import pytest

from rlformulate.ope.bootstrap import Estimate, bootstrap_mean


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


# The numbers of the bootstrap routines before issue 31's item 5 gathered them here (bootstrap_episode_rows
# lived in rlformulate.ope.fqe.fit): moving them must not change one resample.
def test_bootstrap_mean_pinned_to_its_resampling():
    x = np.random.default_rng(11).normal(3.0, 2.0, 33)
    assert bootstrap_mean(x, 700, 0.9, seed=4) == Estimate(2.7186819667033264, 2.2391359455841395, 3.236639627834769)
    assert bootstrap_mean(x[:2], 100, 0.95, seed=9) == Estimate(4.393940307563145, 3.068385534506368, 5.719495080619923)
    assert bootstrap_mean([2.5], 100, 0.95, seed=0) == Estimate(2.5, 2.5, 2.5)


def test_bootstrap_episode_rows_pinned():
    from rlformulate.ope.bootstrap import bootstrap_episode_rows

    episodes = np.array([7, 7, 7, 2, 2, 9, 7, 4, 4, 4, 4, 9])  # episode 7's rows are 0, 1, 2 and 6
    assert bootstrap_episode_rows(episodes, np.random.default_rng([0, 3])).tolist() == [0, 1, 2, 6, 5, 11, 5, 11, 5, 11]
    assert bootstrap_episode_rows(episodes, np.random.default_rng([1, 3])).tolist() == [7, 8, 9, 10, 3, 4, 5, 11, 3, 4]
    assert bootstrap_episode_rows(np.array([5, 5, 5]), np.random.default_rng(0)).tolist() == [0, 1, 2]


@pytest.mark.parametrize("paired", [False, True])
def test_resamples_are_scipys_and_the_interval_agrees_to_the_last_bits(paired):
    """scipy.stats.bootstrap (percentile) draws the same resamples from the same generator; its interval ends
    (scipy.stats.quantile) differ from np.quantile's by at most a few ulps, and it refuses one-value samples."""
    from scipy import stats

    from rlformulate.ope.bootstrap import percentile_bootstrap, percentile_interval

    rng = np.random.default_rng(4)
    g, b = rng.normal(1.0, 2.0, 30), rng.normal(0.0, 1.0, 30 if paired else 17)

    def diff(x, y, axis=-1):
        return x.mean(axis=axis) - y.mean(axis=axis)

    ours = percentile_bootstrap((g, b), diff, paired=paired, n_resamples=500, confidence=0.9, seed=6)
    theirs = stats.bootstrap((g, b), diff, paired=paired, n_resamples=500, confidence_level=0.9, method="percentile",
                             rng=np.random.default_rng(6), vectorized=True)
    assert ours == pytest.approx(tuple(theirs.confidence_interval), rel=1e-14)
    assert percentile_interval(theirs.bootstrap_distribution, 0.9) == ours  # the same replicates, to the bit
    with pytest.raises(ValueError, match="two or more observations"):
        stats.bootstrap((g[:1],), np.mean, method="percentile")
    assert bootstrap_mean(g[:1]) == Estimate(g[0], g[0], g[0])  # ours: every resample of one value is that value
