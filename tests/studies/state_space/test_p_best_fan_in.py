"""P(best) at the fan-in of a state-space study: among the finished candidates, from their paired replicates."""

import pytest
from rich.console import Console

from rlformulate.studies.state_space.report import render_state_space
from rlformulate.studies.state_space.results import with_p_best


def _replicates(values, seed=0, n_fits=1, n0=7):
    return {"seed": seed, "n_fits": n_fits, "n_initial_states": n0, "values": list(values)}


def _entry(name, value, replicates=None, status="finished"):
    e = {"name": name, "status": status, "reused": False, "mlflow_run_id": None, "features": ["x"], "error": None,
         "ope": {"fqe": {"value": value, "ci_low": value - 1, "ci_high": value + 1}} if status == "finished" else {},
         "ground_truth": None}
    if replicates is not None:
        e["fqe_replicates"] = replicates
    return e


def test_p_best_among_the_finished_candidates_and_the_replicates_left_out():
    entries = [_entry("S_orig", 2.0, _replicates([3, 1, 2, 5])), _entry("S_more", 1.0, _replicates([1, 2, 2, 4])),
               _entry("S_less", 9.0, status="failed"), _entry("S_zero", 0.0, _replicates([0, 0, 0, 0]))]
    out, b = with_p_best(entries)
    assert b == 4
    by = {e["name"]: e for e in out}
    assert by["S_orig"]["ope"]["fqe"]["p_best"] == pytest.approx(2.5 / 4)  # best in replicates 0 and 3, tied in 2
    assert by["S_more"]["ope"]["fqe"]["p_best"] == pytest.approx(1.5 / 4)
    assert by["S_zero"]["ope"]["fqe"]["p_best"] == 0.0
    assert by["S_less"]["ope"] == {}  # failed: no P(best)
    assert all("fqe_replicates" not in e for e in out)
    assert "fqe_replicates" in entries[0] and "p_best" not in entries[0]["ope"]["fqe"]  # the input is not changed
    assert by["S_orig"]["ope"]["fqe"]["value"] == 2.0


def test_no_p_best_without_paired_replicates_for_every_finished_candidate():
    unpaired = [_entry("A", 1.0, _replicates([1, 2])), _entry("B", 0.0, _replicates([2, 1], seed=1))]
    missing = [_entry("A", 1.0, _replicates([1, 2])), _entry("B", 0.0)]  # e.g. an entry from before P(best)
    for entries in (unpaired, missing):
        out, b = with_p_best(entries)
        assert b is None and all("p_best" not in e["ope"]["fqe"] for e in out)
        assert all("fqe_replicates" not in e for e in out)
    out, b = with_p_best([_entry("A", 1.0, _replicates([1, 2])), _entry("B", 0.0, status="failed")])
    assert b == 2 and out[0]["ope"]["fqe"]["p_best"] == 1.0  # one finished candidate is best for sure


def _result(entries, gt_pick=None, verdict=None):
    out, b = with_p_best(entries)
    return {"study": "s", "kind": "state_space", "selection_rule": "argmax:fqe", "ranking": ["S_orig", "S_more"],
            "selected": "S_orig", "ope_ties": [], "candidates": out, "verdict": verdict, "ground_truth_selected": gt_pick,
            "p_best_replicates": b, "config": {"ope": {"bootstrap": {"confidence": 0.95}}}}


def _printed(result):
    console = Console(record=True, width=200)
    render_state_space(result, console)
    return console.export_text()


def test_the_table_has_a_p_best_column_and_the_verdict_line_says_it():
    entries = [_entry("S_orig", 2.0, _replicates([3, 1, 2, 5])), _entry("S_more", 1.0, _replicates([1, 2, 2, 4]))]
    text = _printed(_result(entries))
    header = next(line for line in text.splitlines() if "P(best)" in line)
    assert header.index("OPE fqe") < header.index("P(best)")
    assert "0.62" in next(line for line in text.splitlines() if "S_orig *" in line)
    assert "0.38" in next(line for line in text.splitlines() if "S_more" in line)
    assert "selected: S_orig; S_orig is best with probability 0.62" in text  # no ground truth: said with the pick
    assert "P(best): share of 4 paired bootstrap replicates" in text
    gt = [dict(e, ground_truth={"return_mean": 1.0, "return_std": 0.0, "discounted_mean": 1.0, "episodes": 1})
          for e in entries]
    matched = {"verdict": "matches", "best": "S_orig", "regret": {"value": 0.0, "ci_low": 0.0, "ci_high": 0.0},
               "confidence": 0.95, "ground_truth_ties": ["S_orig"]}
    text = _printed(_result(gt, gt_pick="S_orig", verdict=matched))
    assert ("ground-truth best (discounted return): S_orig; the OPE pick matches it; S_orig is best with probability "
            "0.62") in text
    assert "selected: S_orig\n" in text


def test_a_result_from_before_p_best_prints_as_before():
    old = _result([_entry("S_orig", 2.0), _entry("S_more", 1.0)])
    text = _printed(old)
    assert "P(best)" not in text and "probability" not in text and "selected: S_orig" in text


def test_the_html_report_names_every_candidates_p_best(tmp_path):
    from rlformulate.studies.html_report import html_report, p_best_of

    entries = [_entry("S_orig", 2.0, _replicates([3, 1, 2, 5])), _entry("S_more", 1.0, _replicates([1, 2, 2, 4]))]
    result = {**_result(entries), "dataset": {"path": "d.parquet", "n_episodes": 2, "n_transitions": 9,
                                              "fingerprint": "sha256:" + "0" * 64}, "mlflow": {}, "prefect": {}}
    assert p_best_of(result) == {"S_orig": 0.625, "S_more": 0.375}
    page = html_report(result, tmp_path)
    assert "<dt>P(best)</dt><dd>S_orig 0.62, S_more 0.38 (4 paired bootstrap replicates)</dd>" in page
    assert "P(best)" in page.split("<h2>Results</h2>")[1]  # the table's column too
