"""Separation measures against exact answers: pooled standardization, KL/JS closed forms, Cohen's d."""

import math
from pathlib import Path

import numpy as np
import pytest

from rlformulate.studies.reward.separation import (
    bootstrap_mean_difference,
    cohens_d,
    gaussian_kl,
    histogram_distributions,
    js_divergence,
    kl_divergence,
    pooled_standardize,
    separation,
)

GOOD, BAD = np.array([3.0, 4.0, 5.0]), np.array([1.0, 2.0, 3.0])
POOLED_SD = math.sqrt(10 / 6)  # union [3,4,5,1,2,3]: mean 3, squared deviations 0+1+4+4+1+0 over 6

ROOT = Path(__file__).resolve().parents[3]


def test_pooled_standardization_by_hand():
    zg, zb, mu, sd = pooled_standardize(GOOD, BAD)
    assert mu == pytest.approx(3.0) and sd == pytest.approx(POOLED_SD)
    np.testing.assert_allclose(zg, np.array([0.0, 1.0, 2.0]) / POOLED_SD)
    np.testing.assert_allclose(zb, np.array([-2.0, -1.0, 0.0]) / POOLED_SD)
    both = np.concatenate([zg, zb])
    assert both.mean() == pytest.approx(0.0, abs=1e-12) and both.std() == pytest.approx(1.0)


def test_separation_standardizes_together_not_separately():
    """The paper's Lunar Lander table (means ~1e-16) is what separate standardization gives."""
    separately = [(x - x.mean()) / x.std() for x in (GOOD, BAD)]
    assert abs(separately[0].mean() - separately[1].mean()) < 1e-12  # the bug: the difference is gone
    sep = separation(GOOD, BAD, paired=True, n_resamples=200)
    assert sep.mean_good == pytest.approx(1.0 / POOLED_SD)
    assert sep.mean_bad == pytest.approx(-1.0 / POOLED_SD)
    assert sep.mean_difference == pytest.approx(2.0 / POOLED_SD)  # 1.5492
    assert sep.pooled_mean == pytest.approx(3.0) and sep.pooled_sd == pytest.approx(POOLED_SD)


def test_unequal_sizes_use_the_pooled_mean_of_all_values():
    zg, zb, mu, sd = pooled_standardize([0.0], [2.0, 2.0, 2.0])  # union mean 1.5, sd sqrt(0.75)
    assert mu == pytest.approx(1.5) and sd == pytest.approx(math.sqrt(0.75))
    assert zg[0] == pytest.approx(-1.5 / math.sqrt(0.75)) and zb[0] == pytest.approx(0.5 / math.sqrt(0.75))


def test_discrete_kl_and_js_by_hand():
    p, q = [0.5, 0.5], [0.9, 0.1]
    kl = 0.5 * math.log(0.5 / 0.9) + 0.5 * math.log(0.5 / 0.1)  # 0.5108
    assert kl_divergence(p, q) == pytest.approx(kl)
    # m = (p + q) / 2 = [0.7, 0.3]
    js = 0.5 * (0.5 * math.log(0.5 / 0.7) + 0.5 * math.log(0.5 / 0.3)) \
        + 0.5 * (0.9 * math.log(0.9 / 0.7) + 0.1 * math.log(0.1 / 0.3))  # 0.1017
    assert js_divergence(p, q) == pytest.approx(js)
    assert kl_divergence(p, q) != pytest.approx(kl_divergence(q, p))  # KL is not symmetric
    assert kl_divergence([2, 2], [9, 1]) == pytest.approx(kl)  # unnormalized counts are normalized
    assert kl_divergence([1, 0], [0.5, 0.5]) == pytest.approx(math.log(2))  # 0 * log 0 = 0
    assert kl_divergence([0.5, 0.5], [1, 0]) == math.inf


def test_js_is_symmetric_and_at_most_log2():
    rng = np.random.default_rng(3)
    for _ in range(20):
        p, q = rng.random(7), rng.random(7)
        assert js_divergence(p, q) == pytest.approx(js_divergence(q, p))
        assert 0.0 <= js_divergence(p, q) <= math.log(2)
    assert js_divergence([1, 0], [0, 1]) == pytest.approx(math.log(2))  # disjoint supports: the maximum
    assert js_divergence([0.2, 0.8], [0.2, 0.8]) == pytest.approx(0.0)


def test_gaussian_kl_closed_form():
    assert gaussian_kl(0, 1, 0, 1) == 0.0
    assert gaussian_kl(1, 2, 0, 1) == pytest.approx(math.log(0.5) + (4 + 1) / 2 - 0.5)  # 1.3069
    # the discrete KL of finely discretized densities converges to it
    grid = np.linspace(-12, 14, 20001)
    pdf = lambda m, s: np.exp(-0.5 * ((grid - m) / s) ** 2) / s
    assert kl_divergence(pdf(0, 1), pdf(1, 1.5)) == pytest.approx(gaussian_kl(0, 1, 1, 1.5), rel=1e-6)


@pytest.mark.parametrize("estimator, n", [("histogram", 20000), ("kde", 20000)])
def test_estimators_recover_the_gaussian_kl_and_js(estimator, n):
    """KL/JS are invariant under the shared affine map, so the standardized samples' divergences
    are those of the raw Gaussians N(0, 1) and N(1, 1.5^2)."""
    rng = np.random.default_rng(0)
    good, bad = rng.normal(0, 1, n), rng.normal(1, 1.5, n)
    grid = np.linspace(-12, 14, 20001)
    pdf = lambda m, s: np.exp(-0.5 * ((grid - m) / s) ** 2) / s
    js_exact = js_divergence(pdf(0, 1), pdf(1, 1.5))  # 0.0993
    sep = separation(good, bad, paired=False, estimator=estimator, n_bins=60, smoothing=0.5, n_resamples=100)
    assert sep.kl == pytest.approx(gaussian_kl(0, 1, 1, 1.5), rel=0.03)  # 0.3499
    assert sep.js == pytest.approx(js_exact, rel=0.03)
    shifted = separation(100 + 7 * good, 100 + 7 * bad, paired=False, estimator=estimator, n_bins=60, smoothing=0.5, n_resamples=100)
    assert shifted.kl == pytest.approx(sep.kl) and shifted.js == pytest.approx(sep.js)


def test_histogram_smoothing_keeps_kl_finite():
    p, q, edges = histogram_distributions([0.0, 0.0, 0.1], [5.0, 5.0, 5.1], n_bins=4, smoothing=0.5)
    np.testing.assert_allclose(edges, np.linspace(0.0, 5.1, 5))
    np.testing.assert_allclose(p, np.array([3.5, 0.5, 0.5, 0.5]) / 5)  # counts + 0.5 each
    np.testing.assert_allclose(q, np.array([0.5, 0.5, 0.5, 3.5]) / 5)
    assert kl_divergence(p, q) == pytest.approx(0.7 * math.log(7) + 0.1 * math.log(1 / 7))  # = 0.6 log 7


def test_cohens_d_by_hand():
    # means 4 and 2; variances (ddof 1) 4 and 1; pooled variance (2*4 + 2*1) / 4 = 2.5
    assert cohens_d([2.0, 4.0, 6.0], [1.0, 2.0, 3.0]) == pytest.approx(2 / math.sqrt(2.5))
    assert cohens_d([1.0, 2.0, 3.0], [2.0, 4.0, 6.0]) == pytest.approx(-2 / math.sqrt(2.5))
    assert separation(GOOD, BAD, paired=True, n_resamples=100).cohens_d == pytest.approx(2.0)  # pooled sd 1


def test_bootstrap_interval_is_paired_and_brackets_the_value():
    rng = np.random.default_rng(1)
    values = rng.normal(size=50)
    same = bootstrap_mean_difference(values, values.copy(), paired=True, n_resamples=300)
    assert (same.value, same.ci_low, same.ci_high) == (0.0, 0.0, 0.0)  # paired: every resample differs by 0
    est = bootstrap_mean_difference(values + 1.0, values, paired=True, n_resamples=500, seed=2)
    assert est.ci_low < est.value < est.ci_high
    assert est.value == pytest.approx(separation(values + 1.0, values, paired=True, n_resamples=100).mean_difference)


def test_cohens_d_is_none_where_undefined_not_inf_or_zero():
    import math

    from rlformulate.studies.reward.separation import cohens_d, separation

    assert cohens_d([2.0, 2.0], [1.0, 1.0]) is None  # pooled sd 0: was +inf
    assert cohens_d([1.0, 1.0], [2.0, 2.0]) is None  # was -inf
    assert cohens_d([1.0, 1.0], [1.0, 1.0]) is None  # 0/0: was 0.0
    assert cohens_d([1.0], [2.0]) is None  # no degree of freedom: raised
    assert separation([1.0], [2.0], paired=True, n_resamples=10).cohens_d is None  # was 0.0
    assert separation([3.0, 3.0], [1.0, 1.0], paired=True, n_resamples=10).cohens_d is None
    assert cohens_d([2.0, 4.0, 6.0], [1.0, 2.0, 3.0]) == pytest.approx(2 / math.sqrt(2.5))  # defined: unchanged


def test_an_undefined_cohens_d_is_null_in_a_valid_result_and_ranked_last(tmp_path):
    import json

    import jsonschema

    from rlformulate.files import write_json_atomic
    from rlformulate.studies.reward.report import render_reward
    from rlformulate.studies.reward.results import (
        rank_by_separation,
        select_by_separation,
    )
    from rlformulate.studies.reward.separation import separation

    seps = {"flat": separation([2.0, 2.0, 2.0], [1.0, 1.0, 1.0], paired=True, n_resamples=20).to_dict(),
            "r1": separation([2.0, 3.0, 4.0], [1.0, 1.5, 1.0], paired=True, n_resamples=20).to_dict(),
            "r2": separation([2.0, 3.0, 4.0], [2.0, 2.5, 3.0], paired=True, n_resamples=20).to_dict()}
    entries = [{"name": n, "status": "finished", "reused": False, "mlflow_run_id": None, "error": None,
                "separation": s, "ope": {f"fqe_{r}": {"value": 1.0, "ci_low": 0.0, "ci_high": 2.0}
                                         for r in ("good", "bad")}} for n, s in seps.items()]
    assert rank_by_separation(entries, "cohens_d") == ["r1", "r2", "flat"]  # undefined last, not first (+inf)
    assert select_by_separation(entries, ["flat"], "cohens_d") is None  # an undefined value selects nothing
    result = {"study": "s", "kind": "reward", "candidates": entries, "ranking": ["r1", "r2", "flat"],
              "selected": "r1", "selection_rule": "argmax:cohens_d",
              "dataset": {"path": "x", "fingerprint": "sha256:" + "0" * 64, "n_transitions": 3, "n_episodes": 1},
              "mlflow": {"tracking_uri": "sqlite://", "experiment_id": "1", "parent_run_id": "p"}}
    back = json.loads(write_json_atomic(result, tmp_path / "result.json").read_text())
    assert back["candidates"][0]["separation"]["cohens_d"] is None
    jsonschema.validate(back, json.loads((ROOT / "tests/fixtures/result.schema.json").read_text()))
    from rich.console import Console

    console = Console(record=True, width=200)
    render_reward(back, console)  # the report of a result read back from disk
    row = next(line for line in console.export_text().splitlines() if "Cohen's d" in line)
    assert "undefined" in row and "inf" not in row


def test_separation_is_told_whether_samples_are_paired_not_guessing_from_sizes():
    import numpy as np

    from rlformulate.studies.reward.separation import (
        bootstrap_mean_difference,
        separation,
    )

    values = np.random.default_rng(1).normal(size=40)
    with pytest.raises(TypeError):
        bootstrap_mean_difference(values, values)  # no default: the caller says
    with pytest.raises(TypeError):
        separation(values, values)
    paired = bootstrap_mean_difference(values, values.copy(), paired=True, n_resamples=300)
    assert (paired.ci_low, paired.ci_high) == (0.0, 0.0)
    # two independent samples that happen to have equal sizes: each resampled on its own
    unpaired = bootstrap_mean_difference(values, values.copy(), paired=False, n_resamples=300)
    assert unpaired.value == 0.0 and unpaired.ci_low < -0.1 and unpaired.ci_high > 0.1
    with pytest.raises(ValueError, match="paired samples need equal sizes"):
        bootstrap_mean_difference(values, values[:30], paired=True)
    assert bootstrap_mean_difference(values, values[:30], paired=False, n_resamples=50).ci_low < 0
