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


# The numbers of the hand-written KL, JS, Gaussian KDE and bootstrap, computed on the code before issue 31's
# item 5 moved them to scipy (entropy, jensenshannon, gaussian_kde) and to rlformulate.ope.bootstrap: the
# library has to give the same numbers (to 1e-12 relative; the resampling exactly).


def _pin_samples():
    rng = np.random.default_rng(42)
    return rng.normal(2.0, 1.0, 40), rng.normal(0.0, 1.5, 25)


def test_kl_and_js_pinned_to_the_hand_written_ones():
    p, q = np.array([0.05, 0.3, 0.15, 0.4, 0.1]), np.array([0.2, 0.2, 0.2, 0.1, 0.3])
    assert kl_divergence(p, q) == pytest.approx(0.45382901908983286, rel=1e-12)
    assert kl_divergence(q, p) == pytest.approx(0.44465651558114516, rel=1e-12)
    assert js_divergence(p, q) == pytest.approx(0.1052674077344665, rel=1e-12)
    counts_p, counts_q = [3, 0, 7, 1, 9, 0, 2], [1, 4, 2, 2, 0.5, 6, 3]  # unnormalized, with empty bins
    assert kl_divergence(counts_p, counts_q) == pytest.approx(1.4892031000787411, rel=1e-12)
    assert js_divergence(counts_p, counts_q) == pytest.approx(0.33572140979144194, rel=1e-12)


def test_kde_distributions_pinned_to_the_hand_written_kde():
    from rlformulate.studies.reward.separation import kde_distributions

    zg, zb, _, _ = pooled_standardize(*_pin_samples())
    p, q, grid = kde_distributions(zg, zb, 16)
    np.testing.assert_allclose(grid, np.linspace(-4.2218351127303, 3.487161402428975, 16), rtol=1e-12)
    np.testing.assert_allclose(p, [
        9.999999999970055e-13, 9.999999999970055e-13, 9.999999999970055e-13, 6.236309332483e-10,
        3.4715488523016487e-06, 0.000979228626413281, 0.015495355568145412, 0.06010255869926228,
        0.20633054416773083, 0.26485746215530226, 0.2739828323664071, 0.1408356706150863,
        0.027193406818630056, 0.009871617292681665, 0.00034722891692276134, 6.225979347189634e-07], rtol=1e-12)
    np.testing.assert_allclose(q, [
        0.00023468303543824204, 0.004266869348297016, 0.022935572302569825, 0.04446202938419595,
        0.07130002143590576, 0.13228684162571705, 0.18960820802628103, 0.22895373605362335,
        0.18727078902386077, 0.0858630505458265, 0.02684274203412138, 0.005542918077446165,
        0.00042324364601120825, 9.2405661539741e-06, 5.4807035916315905e-08, 8.751591399970287e-11], rtol=1e-12)
    p, q, _ = kde_distributions(zg, zb)  # the default 512 grid points
    np.testing.assert_allclose(p[::64], [
        9.999999999097486e-13, 9.999999999097486e-13, 1.6543648701579824e-08, 0.00022632843861483383,
        0.003877000645714038, 0.008056106159739215, 0.00274170007043933, 0.00021114798286672121], rtol=1e-12)
    np.testing.assert_allclose(q[::64], [
        6.889306838795979e-06, 0.0005839870385198765, 0.0018010058840205619, 0.00498339033215999,
        0.006475033024296576, 0.0016367965704456456, 9.078325055925767e-05, 1.3621542746111464e-07], rtol=1e-12)


def test_kde_of_degenerate_samples_pinned():
    """A constant sample and a one-value sample (no spread: the 1e-3 bandwidth floor), and a tiny spread (floored too)."""
    from rlformulate.studies.reward.separation import kde_distributions

    p, q, grid = kde_distributions([0.5, 0.5, 0.5], [1.0], 12)
    np.testing.assert_allclose(grid, np.linspace(0.497, 1.003, 12), rtol=1e-12)
    floor = np.full(11, 9.999999999889996e-13)
    np.testing.assert_allclose(p, [0.9999999999889997, *floor], rtol=1e-12)
    np.testing.assert_allclose(q, [*floor, 0.9999999999889999], rtol=1e-12)
    p, q, _ = kde_distributions([0.0, 1e-4, 2e-4], [0.001, 0.0012, 0.003, 0.002], 12)
    np.testing.assert_allclose(p, [
        0.0027502920450828993, 0.0245051720162444, 0.11227817442330583, 0.26455762824473855, 0.32058931285612624,
        0.1997953211916428, 0.06403537875706823, 0.01055434639271961, 0.0008945110818977852, 3.897969302784447e-05,
        8.732424538670551e-07, 1.0055691860492412e-08], rtol=1e-12)
    np.testing.assert_allclose(q, [
        3.97386022823757e-05, 0.0007980353425745094, 0.008338446740164646, 0.04586069977465459, 0.1360726687818427,
        0.22956849497343543, 0.2437295893325645, 0.18505262087154634, 0.10345971801664698, 0.038034170700949055,
        0.008110758227072657, 0.0009350586362663968], rtol=1e-12)


def test_bootstrap_mean_difference_pinned_to_its_resampling():
    from rlformulate.ope.bootstrap import Estimate

    g, b = _pin_samples()
    assert bootstrap_mean_difference(g, b, paired=False, n_resamples=500, confidence=0.9, seed=7) == Estimate(
        1.4521167000788429, 1.2936079503673306, 1.6169083483662008)
    assert bootstrap_mean_difference(g[:25], b, paired=True, n_resamples=500, confidence=0.9, seed=7) == Estimate(
        1.3793788916906298, 1.1644614033595175, 1.559315112038525)
    assert bootstrap_mean_difference([1.0], [2.0, 3.0, 5.0], paired=False, n_resamples=300, seed=1) == Estimate(
        -1.5776212754932308, -2.3094010767585034, -1.3333333333333333)
    assert bootstrap_mean_difference([1.0], [2.0], paired=True, n_resamples=300, seed=1) == Estimate(-2.0, -2.0, -2.0)


@pytest.mark.parametrize("estimator, js, kl", [("histogram", 0.23227190528417438, 1.0685870504887365),
                                               ("kde", 0.2966831886043047, 1.4708272258579158)])
def test_separation_pinned(estimator, js, kl):
    sep = separation(*_pin_samples(), paired=False, estimator=estimator, n_resamples=500, seed=7)
    assert sep.js == pytest.approx(js, rel=1e-12) and sep.kl == pytest.approx(kl, rel=1e-12)
    assert (sep.mean_good, sep.mean_bad, sep.mean_difference) == (0.5585064231072472, -0.8936102769715957,
                                                                   1.4521167000788429)
    assert (sep.mean_difference_ci_low, sep.mean_difference_ci_high) == (1.255965666583686, 1.6446374652084619)
    assert (sep.cohens_d, sep.pooled_mean, sep.pooled_sd) == (2.01991920989165, 1.2965240395981845, 1.3280795570450319)
