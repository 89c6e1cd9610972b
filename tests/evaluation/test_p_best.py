"""P(best) from paired bootstrap replicates, on hand-made numbers with exact answers."""

import numpy as np
import pytest

from rlformulate.evaluation.selection import p_best, p_best_text, verdict_text


def test_two_candidates_exact_fractions_with_a_tie_split():
    a = [3.0, 1.0, 2.0, 5.0, 8.0]
    b = [1.0, 2.0, 2.0, 4.0, 7.0]
    # A is highest in replicates 0, 3 and 4, B in 1, replicate 2 is a tie: A = (3 + 1/2) / 5, B = (1 + 1/2) / 5
    assert p_best([a, b]).tolist() == [pytest.approx(0.7), pytest.approx(0.3)]
    assert p_best([a[:4], b[:4]]).tolist() == [pytest.approx(2.5 / 4), pytest.approx(1.5 / 4)]


def test_three_candidates_with_two_and_three_way_ties():
    r = np.array([[1.0, 5.0, 2.0, 0.0],
                  [1.0, 5.0, 3.0, 0.0],
                  [1.0, 4.0, 1.0, 9.0]])
    # replicate 0: three-way tie (1/3 each); 1: A and B tie (1/2 each); 2: B; 3: C
    expected = [(1 / 3 + 1 / 2) / 4, (1 / 3 + 1 / 2 + 1) / 4, (1 / 3 + 1) / 4]
    np.testing.assert_allclose(p_best(r), expected, rtol=0, atol=1e-15)
    assert p_best(r).sum() == pytest.approx(1.0)


def test_one_candidate_is_best_with_certainty_and_bad_input_is_refused():
    assert p_best([[0.3, -2.0]]).tolist() == [1.0]
    for bad in ([], [[]], [1.0, 2.0], np.zeros((2, 2, 2))):
        with pytest.raises(ValueError, match=r"\(C, B\)"):
            p_best(bad)
    with pytest.raises(ValueError, match="NaN"):
        p_best([[1.0, np.nan], [0.0, 0.0]])


def test_pairing_is_what_makes_it_a_probability():
    """B is A minus 0.5 in every replicate: A is always best. The same numbers unpaired (B's order reversed) say 1/2."""
    a = np.array([1.0, 2.0, 3.0, 4.0])
    assert p_best([a, a - 0.5]).tolist() == [1.0, 0.0]
    assert p_best([a, (a - 0.5)[::-1]]).tolist() == [0.5, 0.5]


def _result(p, selected="S_orig", verdict=None):
    cands = [{"name": "S_orig", "status": "finished", "ope": {"fqe": {"value": 1.0, "ci_low": 0.0, "ci_high": 2.0,
                                                                        **({"p_best": p} if p is not None else {})}}}]
    return {"selection_rule": "argmax:fqe", "selected": selected, "candidates": cands, "verdict": verdict}


def test_the_verdict_says_how_likely_the_pick_is_best():
    assert p_best_text(_result(0.8349)) == "S_orig is best with probability 0.83"
    assert p_best_text(_result(None)) == ""  # a result.json from before P(best)
    matches = {"verdict": "matches", "regret": {"value": 0.0, "ci_low": 0.0, "ci_high": 0.0}, "confidence": 0.95}
    assert verdict_text(_result(0.83, verdict=matches)) == "the OPE pick matches it; S_orig is best with probability 0.83"
    assert verdict_text(_result(None, verdict=matches)) == "the OPE pick matches it"
