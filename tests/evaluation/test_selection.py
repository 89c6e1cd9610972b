import pytest

from rlformulate.evaluation.selection import (
    rank,
    rank_by_ground_truth,
    score,
    selection_metric,
    selection_rule,
)


def entry(name, value, low, status="finished", gt=None):
    return {"name": name, "status": status, "ope": {"fqe": {"value": value, "ci_low": low, "ci_high": value + 1}},
            "ground_truth": {"discounted_mean": gt} if gt is not None else None}


def test_rank_argmax_lower_bound_and_failures():
    es = [entry("A", 10, 0, gt=1), entry("B", 8, 7, gt=3), entry("C", 99, 98, status="failed"), entry("D", 9, 5, gt=2)]
    assert rank(es) == ["A", "D", "B"]
    assert rank(es, rule="lower_bound") == ["B", "D", "A"]
    assert rank_by_ground_truth(es) == ["B", "D", "A"]


def _cand(name, value, lo, hi, truth, se):
    return {"name": name, "status": "finished", "ope": {"fqe": {"value": value, "ci_low": lo, "ci_high": hi}},
            "ground_truth": {"discounted_mean": truth, "discounted_se": se}}


def test_verdict_matches_within_noise_and_does_not_match_on_hand_made_numbers():
    from rlformulate.evaluation.selection import (
        ope_ties,
        verdict,
        verdict_text,
        z_value,
    )

    assert z_value(0.95) == pytest.approx(1.959964, abs=1e-5)
    close = [_cand("A", 10, 8, 12, 50.0, 3.0), _cand("B", 9, 7, 11, 52.0, 4.0), _cand("C", 1, 0, 2, 10.0, 1.0)]
    v = verdict(close, "A")  # B is best by 2.0; se of the difference 5.0 -> half-width 9.8: within noise
    assert v["best"] == "B" and v["verdict"] == "within noise of the best"
    assert v["regret"]["value"] == pytest.approx(2.0)
    assert v["regret"]["ci_low"] == pytest.approx(2.0 - 1.959964 * 5.0, abs=1e-4)
    assert v["ground_truth_ties"] == ["B", "A"]  # C's interval (10 +- 2) is far below B's
    assert ope_ties(close, "fqe") == ["A", "B"]  # [7, 11] overlaps [8, 12]; C's [0, 2] does not
    assert "within noise of the best (regret 2.00 [" in verdict_text({"verdict": v, "selected": "A"})

    far = [_cand("A", 10, 8, 12, 10.0, 1.0), _cand("B", 9, 7, 11, 52.0, 1.0)]
    v = verdict(far, "A")
    assert v["verdict"] == "does not match" and v["regret"]["ci_low"] > 0 and v["ground_truth_ties"] == ["B"]
    assert verdict_text({"verdict": v, "selected": "A"}).startswith("the OPE pick does NOT match it (regret 42.00")
    v = verdict(far, "B")
    assert v["verdict"] == "matches" and v["regret"] == {"value": 0.0, "ci_low": 0.0, "ci_high": 0.0}
    assert verdict(far, None) is None


def test_ground_truth_standard_errors():
    from rlformulate.evaluation.ground_truth import GroundTruth

    gt = GroundTruth(return_mean=1.0, return_std=4.0, discounted_mean=2.0, discounted_std=3.0, length_mean=5.0,
                     episodes=9).to_dict()
    assert gt["return_se"] == pytest.approx(4.0 / 3) and gt["discounted_se"] == pytest.approx(1.0)


def test_fqe_convergence_flag_on_synthetic_curves():
    from rlformulate.ope.fqe.convergence import fqe_convergence

    settled = fqe_convergence([1.0, 20.0, 40.0, 49.0, 50.0, 50.5], window=3, tolerance=0.05)
    assert settled["converged"] is True and settled["drift"] == pytest.approx(1.5 / 50.5)
    rising = fqe_convergence([1.0, 20.0, 40.0, 49.0, 55.0, 62.0], window=3, tolerance=0.05)
    assert rising["converged"] is False and rising["drift"] == pytest.approx(13.0 / 62.0)
    near_zero = fqe_convergence([0.1, 0.2, 0.15], window=3, tolerance=0.05)  # |V| < 1: the floor keeps it sane
    assert near_zero["converged"] is False and near_zero["drift"] == pytest.approx(0.1)
    assert fqe_convergence([3.0, 4.0], window=3, tolerance=0.05)["converged"] is None


def test_the_ties_line_names_only_what_has_ties():
    """Without ground truth the printed ties line is OPE's alone (it said "the ground truth cannot tell [] apart")."""
    from rich.console import Console

    from rlformulate.studies.state_space.report import render_state_space

    cands = [dict(entry(n, v, v - 2), features=["x"]) for n, v in (("A", 10), ("B", 9.5), ("C", 1))]
    result = {"study": "s", "kind": "state_space", "selection_rule": "argmax:fqe", "ranking": ["A", "B", "C"],
              "selected": "A", "ope_ties": ["A", "B"], "candidates": cands, "verdict": None,
              "ground_truth_selected": None, "ope": {"bootstrap": {"confidence": 0.95}}}
    console = Console(record=True, width=200)
    render_state_space(result, console)
    text = console.export_text()
    assert "ties: OPE cannot tell ['A', 'B'] apart" in text and "ground truth cannot tell" not in text
    result["verdict"] = {"ground_truth_ties": ["A", "C"]}
    console = Console(record=True, width=200)
    render_state_space(result, console)
    assert "; the ground truth cannot tell ['A', 'C'] apart" in console.export_text()


def test_the_printed_table_says_which_alias_names_the_best_trained_policy():
    from rich.console import Console

    from rlformulate.studies.state_space.report import render_state_space

    cands = [dict(entry(n, v, v - 2), features=["x"]) for n, v in (("random", 10), ("A", 5))]
    result = {"study": "s", "kind": "state_space", "selection_rule": "argmax:fqe", "ranking": ["random", "A"],
              "selected": "random", "ope_ties": [], "candidates": cands, "verdict": None,
              "ground_truth_selected": None, "ope": {"bootstrap": {"confidence": 0.95}},
              "best_trained": {"model": "s-policy", "alias": "best-trained", "version": "3", "candidate": "A"}}

    def printed():
        console = Console(record=True, width=200)
        render_state_space(result, console)
        return console.export_text()

    assert "registered: models:/s-policy@best-trained = A, version 3 (no @champion: random has no policy)" in printed()
    result["champion"] = {"model": "s-policy", "alias": "champion", "version": "3"}
    assert "registered: models:/s-policy@champion (also @best-trained), version 3" in printed()
    del result["champion"], result["best_trained"]
    assert "registered:" not in printed()  # an older result, or nothing trained


def _entry(name, value, low):
    return {"name": name, "status": "finished", "ope": {"fqe": {"value": value, "ci_low": low, "ci_high": value + 1}}}


def test_an_unknown_selection_rule_raises_instead_of_acting_as_argmax():
    entries = [_entry("A", 10.0, 0.0), _entry("B", 5.0, 4.0)]
    assert rank(entries, "fqe", "argmax") == ["A", "B"]
    assert rank(entries, "fqe", "lower_bound") == ["B", "A"]
    for call in (lambda: rank(entries, "fqe", "lowerbound"), lambda: score(entries[0], "fqe", "max"),
                 lambda: selection_metric("fqe", "median"), lambda: selection_rule("fqe", "")):
        with pytest.raises(ValueError, match="unknown selection rule"):
            call()
    with pytest.raises(ValueError, match="unknown selection rule"):
        rank([], "fqe", "lowerbound")  # even with nothing to rank
