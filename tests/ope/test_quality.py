"""Quality metrics of an estimator, against hand-computed answers."""

import math

import pytest

from rlformulate.ope.quality import estimator_quality

NAMES = ["random", "avg", "best", "worst"]
TRUTH = [-150.0, -100.0, 140.0, -200.0]


def test_perfect_ranking_with_an_offset():
    q = estimator_quality([-140.0, -90.0, 150.0, -190.0], TRUTH, NAMES)
    assert q.spearman == pytest.approx(1.0) and q.kendall == pytest.approx(1.0)
    assert q.regret_at_1 == 0.0 and q.top_pick == q.true_best == "best"
    assert q.mean_abs_error == pytest.approx(10.0)
    assert q.mean_rel_error == pytest.approx((10 / 150 + 10 / 100 + 10 / 140 + 10 / 200) / 4)
    assert q.n_policies == 4


def test_swapped_top_two():
    # ranks of the estimates: worst < random < best < avg; truth: worst < random < avg < best
    q = estimator_quality([-150.0, 200.0, 100.0, -200.0], TRUTH, NAMES)
    # Spearman: d = (0, 1, -1, 0) on ranks -> 1 - 6 * 2 / (4 * 15) = 0.8
    assert q.spearman == pytest.approx(0.8)
    # Kendall: 6 pairs, 1 discordant (avg, best) -> (5 - 1) / 6
    assert q.kendall == pytest.approx(4 / 6)
    assert q.top_pick == "avg" and q.regret_at_1 == pytest.approx(240.0)
    assert q.mean_abs_error == pytest.approx((0 + 300 + 40 + 0) / 4)
    assert q.mean_rel_error == pytest.approx((300 / 100 + 40 / 140) / 4)


def test_reversed_ranking():
    q = estimator_quality([3.0, 2.0, 1.0], [1.0, 2.0, 3.0])
    assert q.spearman == pytest.approx(-1.0) and q.kendall == pytest.approx(-1.0)
    assert q.regret_at_1 == pytest.approx(2.0) and q.top_pick == "0" and q.true_best == "2"


def test_relative_error_floor_guards_a_true_value_near_zero():
    q = estimator_quality([1.0, 10.5], [0.001, 10.0], relative_error_floor=1.0)
    assert q.mean_rel_error == pytest.approx((0.999 / 1.0 + 0.5 / 10.0) / 2)
    q = estimator_quality([1.0, 10.5], [0.001, 10.0], relative_error_floor=0.5)
    assert q.mean_rel_error == pytest.approx((0.999 / 0.5 + 0.5 / 10.0) / 2)


def test_undefined_correlations_are_none():
    one = estimator_quality([5.0], [3.0])
    assert one.spearman is None and one.kendall is None
    assert one.regret_at_1 == 0.0 and one.mean_abs_error == 2.0
    flat = estimator_quality([7.0, 7.0, 7.0], [1.0, 2.0, 3.0])
    assert flat.spearman is None and flat.kendall is None
    assert flat.top_pick == "0" and flat.regret_at_1 == pytest.approx(2.0)  # ties: the first listed
    with pytest.raises(ValueError, match="same positive length"):
        estimator_quality([1.0], [1.0, 2.0])
    assert not math.isnan(estimator_quality([1.0, 2.0], [2.0, 1.0]).spearman)


def test_normalized_regret_at_k_on_hand_made_numbers():
    from rlformulate.ope.quality import normalized_regret_at_k

    # truths 10, 40, 20, 0: best 40, worst 0; the estimates rank c > a > b > d
    est, gt = [5.0, 1.0, 9.0, -3.0], [10.0, 40.0, 20.0, 0.0]
    assert normalized_regret_at_k(est, gt, 1) == pytest.approx((40 - 20) / 40)  # picks c
    assert normalized_regret_at_k(est, gt, 2) == pytest.approx((40 - 20) / 40)  # c, a: the best of them is 20
    assert normalized_regret_at_k(est, gt, 3) == 0.0  # c, a, b holds the best
    assert normalized_regret_at_k(est, gt, 10) == 0.0  # k beyond n: every policy
    assert normalized_regret_at_k([0.0, 1.0], [3.0, -1.0], 1) == 1.0  # the worst picked
    assert normalized_regret_at_k([7.0, 7.0, 7.0], [1.0, 2.0, 3.0], 1) == pytest.approx(1.0)  # ties: the first listed
    assert normalized_regret_at_k([1.0, 2.0], [5.0, 5.0], 1) == 0.0  # equal truths: any pick is best
    with pytest.raises(ValueError, match="at least 1"):
        normalized_regret_at_k([1.0], [1.0], 0)


def test_interval_coverage_counts_the_intervals_holding_the_truth():
    from rlformulate.ope.quality import interval_coverage

    low, high = [0.0, 5.0, -1.0, 2.0], [1.0, 6.0, 1.0, 3.0]
    assert interval_coverage(low, high, [0.5, 7.0, 1.0, 2.5]) == (0.75, 3)  # an end counts as inside
    assert interval_coverage(low, high, [9.0] * 4) == (0.0, 0)
    with pytest.raises(ValueError, match="same positive length"):
        interval_coverage([0.0], [1.0, 2.0], [0.5])


def test_estimator_quality_carries_dopes_metrics_beside_the_old_ones():
    q = estimator_quality([-150.0, 200.0, 100.0, -200.0], TRUTH, NAMES, ci_low=[-160.0, 150.0, 90.0, -250.0],
                          ci_high=[-140.0, 250.0, 150.0, -210.0])
    # picks avg (-100); best 140, worst -200: (140 + 100) / 340; its top 5 holds every policy
    assert q.normalized_regret_at_1 == pytest.approx(240 / 340) and q.normalized_regret_at_5 == 0.0
    assert (q.coverage, q.n_covered) == (0.5, 2)  # random's [-160, -140] and best's [90, 150]
    d = q.to_dict()
    assert {"spearman", "kendall", "regret_at_1", "mean_abs_error", "mean_rel_error"} <= set(d)
    assert d["regret_at_1"] == pytest.approx(240.0) and d["coverage"] == 0.5
    no_ci = estimator_quality([1.0, 2.0], [2.0, 1.0])
    assert no_ci.coverage is None and no_ci.n_covered is None and no_ci.normalized_regret_at_1 == 1.0


# The correlations before issue 31's item 5 gave the guard one home (shared with the sweep's Spearman).
@pytest.mark.parametrize("estimates, truths, rho, tau", [
    ([3.0, 1.0, 2.0, 5.0, 4.0], [2.5, 0.5, 3.0, 9.0, 1.0], 0.6, 0.39999999999999997),
    ([1.0, 2.0, 2.0, 3.0], [4.0, 4.0, 1.0, 0.0], -0.8333333333333335, -0.7999999999999999),  # ties
    ([math.inf, 1.0, 2.0], [1.0, 2.0, 3.0], -0.5, -0.33333333333333337),
    ([1.0, 2.0], [3.0, 3.0], None, None),  # constant truth
    ([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], None, None),
    ([1.0, math.nan, 3.0], [1.0, 2.0, 3.0], None, None),  # a NaN estimate: undefined, not NaN
])
def test_correlations_pinned(estimates, truths, rho, tau):
    q = estimator_quality(estimates, truths)
    assert (q.spearman, q.kendall) == (rho, tau)
