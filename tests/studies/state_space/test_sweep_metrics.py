"""DOPE's metrics of a sweep, per seed and across seeds, on hand-made results."""

import pytest
from rich.console import Console

from rlformulate.studies.state_space.sweep import (
    dope_metrics,
    render_sweep,
    seed_entry,
    summarize,
)


def _cand(name, value, low, high, truth, status="finished"):
    return {"name": name, "status": status, "ope": {"fqe": {"value": value, "ci_low": low, "ci_high": high}},
            "ground_truth": {"discounted_mean": truth} if truth is not None else None}


def _result(cands, selected, rule="argmax"):
    return {"candidates": cands, "selected": selected, "selection_rule": f"{rule}:fqe", "verdict": None,
            "mlflow": {"parent_run_id": "p"}}


SEED0 = [_cand("A", 50.0, 40.0, 60.0, 30.0), _cand("B", 45.0, 44.0, 46.0, 45.0), _cand("C", 0.0, -5.0, 5.0, 0.0)]


def test_dope_metrics_of_one_seed():
    m = dope_metrics(_result(SEED0, "A"))
    # argmax picks A (truth 30); best B (45), worst C (0): (45 - 30) / 45
    assert m["normalized_regret_at_1"] == pytest.approx(15 / 45)
    assert m["mean_abs_error"] == pytest.approx((20 + 0 + 0) / 3)
    assert (m["covered"], m["graded"], m["coverage"]) == (2, 3, pytest.approx(2 / 3))  # A's [40, 60] misses 30
    lower = dope_metrics(_result(SEED0, "B", rule="lower_bound"))  # the pick by ci_low: B, the best
    assert lower["normalized_regret_at_1"] == 0.0
    failed = dope_metrics(_result([_cand("A", 1.0, 0.0, 2.0, None), _cand("B", 0, 0, 0, 1.0, status="failed")], "A"))
    assert failed == {"normalized_regret_at_1": None, "mean_abs_error": None, "coverage": None, "covered": 0,
                      "graded": 0}


def test_the_summary_pools_coverage_over_candidate_seed_cases():
    seed1 = [_cand("A", 10.0, 0.0, 20.0, 10.0), _cand("B", 30.0, 25.0, 35.0, 0.0)]  # picks B, the worst
    entries = [seed_entry(0, _result(SEED0, "A")), seed_entry(1, _result(seed1, "B")),
               {"seed": 2, "status": "failed", "error": "boom", "failed": []}]
    assert entries[1]["normalized_regret_at_1"] == 1.0 and (entries[1]["covered"], entries[1]["graded"]) == (1, 2)
    s = summarize(entries)
    assert s["normalized_regret_at_1"] == {"mean": pytest.approx((1 / 3 + 1) / 2), "median": pytest.approx(2 / 3),
                                           "max": 1.0}
    assert s["coverage"] == {"covered": 3, "cases": 5, "share": pytest.approx(0.6)}
    assert s["mean_abs_error"]["mean"] == pytest.approx((20 / 3 + 30 / 2) / 2)
    console = Console(record=True, width=240)
    render_sweep({"study": "s", "varies": ["seed"], "entries": entries, "summary": s}, console)
    text = console.export_text()
    assert "normalized regret@1 (DOPE): mean 0.67, median 0.67, max 1.00" in text
    assert "OPE intervals holding the discounted truth: 3/5 (candidate, seed) cases (60%)" in text


def test_seed_entries_from_before_the_dope_metrics_still_summarize():
    old = {"seed": 0, "status": "finished", "pick": "A", "verdict": "matches", "spearman": 1.0,
           "regret": {"value": 0.0, "ci_low": 0.0, "ci_high": 0.0}}
    s = summarize([old])
    assert s["normalized_regret_at_1"] is None and s["coverage"] is None and s["mean_abs_error"] is None
