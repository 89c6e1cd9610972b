"""The sweep's rank correlation of a study's estimates against its ground truth, on hand-made results."""

import math

import pytest

from rlformulate.studies.state_space.sweep import spearman


def _result(values, truths, rule="argmax:fqe", statuses=None):
    est = rule.split(":")[-1]
    return {"selection_rule": rule, "candidates": [
        {"name": f"c{i}", "status": (statuses or {}).get(i, "finished"), "ope": {est: {"value": v}},
         "ground_truth": {"discounted_mean": t}} for i, (v, t) in enumerate(zip(values, truths))]}


# The numbers before issue 31's item 5 gave the guard one home (rlformulate.ope.quality).
@pytest.mark.parametrize("values, truths, rho", [
    ([3.0, 1.0, 2.0, 5.0, 4.0], [2.5, 0.5, 3.0, 9.0, 1.0], 0.6),
    ([1.0, 2.0, 2.0, 3.0], [4.0, 4.0, 1.0, 0.0], -0.8333333333333335),  # ties
    ([math.inf, 1.0, 2.0], [1.0, 2.0, 3.0], -0.5),
    ([1.0, 2.0, 3.0], [3.0, 1.0, 2.0], -0.5),
    ([1.0, 2.0], [3.0, 3.0], None),  # constant truth
    ([7.0], [1.0], None),  # one candidate
    ([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], None),  # constant estimates
    ([], [], None),
])
def test_spearman_pinned(values, truths, rho):
    assert spearman(_result(values, truths)) == rho


def test_spearman_counts_finished_candidates_with_the_rule_estimator_only():
    result = _result([3.0, 1.0, 2.0, 5.0, 4.0], [2.5, 0.5, 3.0, 9.0, 1.0], rule="lower_bound:wdr",
                     statuses={3: "failed"})
    assert spearman(result) == pytest.approx(0.2, rel=1e-12)  # c3 left out: ranks (3,1,2,4) vs (3,1,4,2)
    assert spearman(_result([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], rule="argmax:fqe") | {"selection_rule": "argmax:dm"}) is None


def test_a_nan_estimate_gives_no_correlation_as_in_estimator_quality():
    """The one guard (rlformulate.ope.quality.spearman): the sweep's own returned NaN here, which sweep.json
    writes as null anyway but which made the summary's mean NaN."""
    assert spearman(_result([1.0, math.nan, 3.0], [1.0, 2.0, 3.0])) is None
