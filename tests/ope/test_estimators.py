"""Every registered estimator through the shared tabular tester (tests/mdp.py)."""

from dataclasses import replace

import numpy as np
import pytest

from rlformulate.ope.bootstrap import bootstrap_mean
from rlformulate.ope.estimators import estimator_names, get_estimator
from rlformulate.ope.intervals import bootstrap_estimator, resample_counts
from rlformulate.ope.terms import ImportanceWeightOverflow
from tests.mdp import (
    MU,
    PI,
    TabularQModel,
    estimates,
    make_mdp,
    reference_estimate,
)

# What each estimator guarantees. A new registered estimator fails the first test until it is
# listed here, and is then run through every check its properties name.
PROPERTIES = {
    "is": {"unbiased"},
    "pdis": {"unbiased"},
    "dr": {"unbiased", "exact_with_exact_q"},
    "wis": {"consistent"},
    "wpdis": {"consistent"},
    "wdr": {"consistent", "exact_with_exact_q"},
    "dm": {"exact_with_exact_q"},
}
IMPORTANCE_WEIGHTED = [n for n in PROPERTIES if n != "dm"]

MDP = make_mdp()
TRUE_VALUE = MDP.value(PI)
EXACT_Q = TabularQModel(MDP.q_values(PI))
# a wrong Q model: DR stays unbiased and WDR consistent with it, which is the point of DR
NOISY_Q = TabularQModel(MDP.q_values(PI) + np.random.default_rng(1).normal(0.0, 0.5, (6, 4, 2)))


def with_property(prop):
    return [n for n, props in PROPERTIES.items() if prop in props]


def noisy_q_for(name):
    return NOISY_Q if get_estimator(name).needs_q_model else None


@pytest.fixture(scope="module")
def many_datasets():
    return MDP.datasets(MU, n_datasets=300, n_episodes=50, seed=0)


def test_every_registered_estimator_has_declared_properties():
    assert set(estimator_names()) == set(PROPERTIES)


@pytest.mark.parametrize("name", IMPORTANCE_WEIGHTED + ["dm"])
def test_matches_naive_reference_implementation(name):
    batch = MDP.sample(MU, 40, np.random.default_rng(3))
    assert len(set(batch.lengths)) > 2  # episodes of different lengths exercise the padding
    q = NOISY_Q if get_estimator(name).needs_q_model else None
    got = get_estimator(name).estimate(batch, MDP.policy(PI), MDP.gamma, q)
    want = reference_estimate(name, batch, MDP.policy(PI).action_probs, MDP.gamma, q)
    assert got.value == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert got.per_episode.mean() == pytest.approx(got.value, rel=1e-12)


@pytest.mark.parametrize("name", with_property("unbiased"))
def test_unbiased_over_many_datasets(name, many_datasets):
    e = estimates(name, many_datasets, MDP, PI, noisy_q_for(name))
    se = e.std(ddof=1) / np.sqrt(len(e))
    assert abs(e.mean() - TRUE_VALUE) < 3 * se
    # the test has power: ignoring the weights (estimating the behaviour's value) would fail it
    assert abs(MDP.value(MU) - TRUE_VALUE) > 10 * se


@pytest.mark.parametrize("name", with_property("consistent"))
def test_consistent_error_shrinks_with_n(name):
    rmse = []
    for n in (20, 200, 2000):
        e = estimates(name, MDP.datasets(MU, 20, n, seed=n), MDP, PI, noisy_q_for(name))
        rmse.append(np.sqrt(np.mean((e - TRUE_VALUE) ** 2)))
    assert rmse[0] > rmse[1] > rmse[2]
    assert rmse[2] < rmse[0] / 4  # ~1/sqrt(n): a factor 10 expected
    assert rmse[2] < 0.05 * TRUE_VALUE


@pytest.mark.parametrize("name", with_property("exact_with_exact_q"))
def test_exact_q_gives_the_exact_value_with_deterministic_dynamics(name):
    # deterministic transitions and rewards, fixed s0: every term r + gamma V(s') - Q(s, a) is 0
    det = MDP.deterministic()
    q = TabularQModel(det.q_values(PI))
    e = estimates(name, det.datasets(MU, 20, 30, seed=5), det, PI, q)
    assert np.allclose(e, det.value(PI), rtol=0, atol=1e-9)
    assert np.std(estimates("pdis", det.datasets(MU, 20, 30, seed=5), det, PI)) > 0.1  # IS is not


def test_dm_with_exact_q_equals_the_dp_value_on_stochastic_dynamics(many_datasets):
    e = estimates("dm", many_datasets[:20], MDP, PI, EXACT_Q)
    assert np.allclose(e, TRUE_VALUE, rtol=0, atol=1e-12)


def test_dr_with_exact_q_is_unbiased_and_beats_pdis_variance(many_datasets):
    # stochastic transitions: DR is not exact, but the action noise is removed
    dr = estimates("dr", many_datasets, MDP, PI, EXACT_Q)
    pdis = estimates("pdis", many_datasets, MDP, PI)
    assert abs(dr.mean() - TRUE_VALUE) < 3 * dr.std(ddof=1) / np.sqrt(len(dr))
    assert dr.std() < 0.6 * pdis.std()


@pytest.mark.parametrize("name", IMPORTANCE_WEIGHTED)
def test_on_policy_ess_is_n(name):
    batch = MDP.sample(MU, 50, np.random.default_rng(4))
    r = get_estimator(name).estimate(batch, MDP.policy(MU), MDP.gamma, noisy_q_for(name))
    assert r.ess == pytest.approx(50.0, rel=1e-12)
    assert r.max_weight == pytest.approx(1.0, rel=1e-12)
    if not get_estimator(name).needs_q_model:  # IS family on-policy is the Monte Carlo mean
        assert r.value == pytest.approx(batch.discounted_returns(MDP.gamma).mean(), rel=1e-12)


@pytest.mark.parametrize("name", IMPORTANCE_WEIGHTED)
def test_off_policy_ess_is_kong_formula_and_below_n(name):
    batch = MDP.sample(MU, 50, np.random.default_rng(4))
    s = batch.observations[:, 0].astype(int)
    rho = PI[s, batch.actions] / MU[s, batch.actions]
    W = np.multiply.reduceat(rho, batch.episode_starts[:-1])
    r = get_estimator(name).estimate(batch, MDP.policy(PI), MDP.gamma, noisy_q_for(name))
    assert r.ess == pytest.approx(W.sum() ** 2 / (W**2).sum(), rel=1e-10)
    assert r.ess < 45
    assert r.max_weight == pytest.approx(W.max(), rel=1e-10)


def test_dm_reports_no_ess():
    batch = MDP.sample(MU, 10, np.random.default_rng(4))
    r = get_estimator("dm").estimate(batch, MDP.policy(PI), MDP.gamma, EXACT_Q)
    assert r.ess is None and r.max_weight is None


def test_clipping_bounds_the_weights():
    batch = MDP.sample(MU, 200, np.random.default_rng(6))
    policy = MDP.policy(PI)
    plain = get_estimator("is").estimate(batch, policy, MDP.gamma)
    assert plain.max_weight > 2.0
    clipped = get_estimator("is", clip=2.0).estimate(batch, policy, MDP.gamma)
    assert clipped.max_weight == pytest.approx(2.0)
    assert clipped.value < plain.value  # rewarding episodes were the heavily weighted ones here
    loose = get_estimator("is", clip=1e9).estimate(batch, policy, MDP.gamma)
    assert loose.value == pytest.approx(plain.value, rel=1e-12)


def test_weight_overflow_is_reported_with_a_fix():
    batch = MDP.sample(MU, 5, np.random.default_rng(6))
    tiny = replace(batch, behavior_probs=np.full(batch.n_steps, 1e-200))
    with pytest.raises(ImportanceWeightOverflow, match="clip"):
        get_estimator("wis").estimate(tiny, MDP.policy(PI), MDP.gamma)
    assert np.isfinite(get_estimator("wis", clip=1e6).estimate(tiny, MDP.policy(PI), MDP.gamma).value)


def test_missing_q_model_and_unknown_name_are_explained():
    batch = MDP.sample(MU, 5, np.random.default_rng(6))
    with pytest.raises(ValueError, match="needs a q_model"):
        get_estimator("wdr").estimate(batch, MDP.policy(PI), MDP.gamma)
    with pytest.raises(ValueError, match="known: .*wdr"):
        get_estimator("fqe-is")


@pytest.mark.parametrize("name", IMPORTANCE_WEIGHTED + ["dm"])
def test_bootstrap_equals_recomputing_on_resampled_episodes(name):
    batch = MDP.sample(MU, 30, np.random.default_rng(8))
    est, policy, q = get_estimator(name), MDP.policy(PI), NOISY_Q
    got = bootstrap_estimator(est, batch, policy, MDP.gamma, q, n_resamples=40, seed=3)
    idx = np.random.default_rng(3).integers(0, 30, size=(40, 30))
    boot = [est.estimate(batch.subset(i), policy, MDP.gamma, q).value for i in idx]
    low, high = np.quantile(boot, [0.025, 0.975])
    assert (got.ci_low, got.ci_high) == (pytest.approx(low, rel=1e-10), pytest.approx(high, rel=1e-10))
    assert got.value == pytest.approx(est.estimate(batch, policy, MDP.gamma, q).value, rel=1e-12)
    assert np.array_equal(resample_counts(30, 40, 3)[0], np.bincount(idx[0], minlength=30))


def test_bootstrap_of_a_mean_estimator_agrees_with_bootstrap_mean():
    batch = MDP.sample(MU, 100, np.random.default_rng(9))
    r = get_estimator("pdis").estimate(batch, MDP.policy(PI), MDP.gamma)
    a = bootstrap_estimator(get_estimator("pdis"), batch, MDP.policy(PI), MDP.gamma, seed=5)
    b = bootstrap_mean(r.per_episode, n_resamples=1000, seed=5)
    assert (a.value, a.ci_low, a.ci_high) == pytest.approx((b.value, b.ci_low, b.ci_high), rel=1e-10)


COVERAGE_DATASETS, COVERAGE_EPISODES, NOMINAL = 200, 1000, 0.95


@pytest.fixture(scope="module")
def coverage_datasets():
    return MDP.datasets(MU, COVERAGE_DATASETS, COVERAGE_EPISODES, seed=7)


@pytest.mark.parametrize("name", IMPORTANCE_WEIGHTED)
def test_bootstrap_interval_covers_truth_near_nominal_rate(name, coverage_datasets):
    """Coverage of the nominal-95% interval over 200 independent datasets, within 3 binomial SEs of 0.95.

    SE = sqrt(0.95 * 0.05 / 200) = 0.0154, so the band is [0.904, 0.996], where the old band
    0.85-0.99 let a 90% interval through: on these datasets a 90% interval covers is 0.900,
    pdis 0.860, dr 0.905, wis 0.880, wpdis 0.910, wdr 0.900 (four of six fail the band; 200
    datasets cannot tell the other two apart), the 95% one 0.935, 0.950, 0.955, 0.950, 0.955,
    0.950. The datasets hold 1000 episodes each because the percentile bootstrap under-covers
    on small samples of skewed importance weights: with 3000 datasets of 100 episodes (500
    resamples), is 0.882, pdis 0.922, dr 0.938, wis 0.867, wpdis 0.911, wdr 0.936; with 1000
    datasets of 1000 episodes, 0.933, 0.947, 0.944, 0.940, 0.950, 0.941.
    """
    est, policy, q = get_estimator(name), MDP.policy(PI), noisy_q_for(name)
    covered = [
        (e := bootstrap_estimator(est, b, policy, MDP.gamma, q, n_resamples=300, confidence=NOMINAL, seed=i)).ci_low
        <= TRUE_VALUE <= e.ci_high
        for i, b in enumerate(coverage_datasets)
    ]
    se = np.sqrt(NOMINAL * (1 - NOMINAL) / COVERAGE_DATASETS)
    assert NOMINAL - 3 * se <= np.mean(covered) <= NOMINAL + 3 * se, (np.mean(covered), se)


# The episode bootstrap's numbers before issue 31's item 5 gave the resampling one home (rlformulate.ope.bootstrap).
@pytest.mark.parametrize("name, expected", [
    ("is", (4.282898018411111, 1.4700482078922215, 9.560236312260555)),
    ("wis", (4.062459915696707, 2.394333632172856, 5.303620617720174)),
    ("dr", (3.5254529240471024, 3.2014107007166475, 3.8504965733695027)),
])
def test_bootstrap_estimator_pinned(name, expected):
    batch = MDP.sample(MU, 30, np.random.default_rng(8))
    got = bootstrap_estimator(get_estimator(name), batch, MDP.policy(PI), MDP.gamma, NOISY_Q, n_resamples=40,
                              confidence=0.9, seed=3)
    # to the last bits but one: other CPUs sum in another order (1 ulp seen on an AMD EPYC); a changed resample is far off
    assert (got.value, got.ci_low, got.ci_high) == pytest.approx(expected, rel=1e-13, abs=0)
    assert resample_counts(4, 3, 2).tolist() == [[1.0, 2.0, 0.0, 1.0], [1.0, 2.0, 0.0, 1.0], [0.0, 1.0, 2.0, 1.0]]
