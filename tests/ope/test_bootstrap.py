import numpy as np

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
