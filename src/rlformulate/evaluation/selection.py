"""Ranking and selection among finished candidates, the probability that each is best (P(best)), and a verdict
against the ground truth that knows about ties."""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

RULES = ("argmax", "lower_bound")


def check_rule(rule: str) -> str:
    """``rule`` if it is one of ``RULES``; an unknown rule raises ValueError (it is never taken as argmax)."""
    if rule not in RULES:
        raise ValueError(f"unknown selection rule {rule!r}; expected one of {list(RULES)}")
    return rule


def score(entry: dict, estimator: str, rule: str) -> float:
    est = entry["ope"][estimator]
    return est["ci_low"] if check_rule(rule) == "lower_bound" else est["value"]


def rank(entries: list[dict], estimator: str = "fqe", rule: str = "argmax") -> list[str]:
    """Names of finished candidates, best first, by the OPE estimate (or its lower bound)."""
    check_rule(rule)
    done = [e for e in entries if e["status"] == "finished" and estimator in e.get("ope", {})]
    return [e["name"] for e in sorted(done, key=lambda e: score(e, estimator, rule), reverse=True)]


def rank_by_ground_truth(entries: list[dict], key: str = "discounted_mean") -> list[str]:
    done = [e for e in entries if e["status"] == "finished" and e.get("ground_truth")]
    return [e["name"] for e in sorted(done, key=lambda e: e["ground_truth"][key], reverse=True)]


def selection_rule(estimator: str, rule: str) -> str:
    return f"{check_rule(rule)}:{estimator}"


def selection_metric(estimator: str, rule: str) -> str:
    """The MLflow metric ``rank`` orders by: ``ope.<estimator>.value``, or ``.ci_low`` for the lower bound."""
    return f"ope.{estimator}.{'ci_low' if check_rule(rule) == 'lower_bound' else 'value'}"


def estimate_columns(estimators: list[str]) -> list[str]:
    """The metrics users sort candidates by, named alike in every study kind."""
    return [f"ope.{e}.{q}" for e in estimators for q in ("value", "ci_low", "ci_high")] + [
        "gt.discounted_mean", "gt.return_mean"]


def z_value(confidence: float) -> float:
    """The two-sided normal quantile of ``confidence`` (1.96 for 0.95)."""
    return float(norm.ppf(0.5 + confidence / 2))


def ope_ties(entries: list[dict], estimator: str, rule: str = "argmax") -> list[str]:
    """Finished candidates whose OPE interval overlaps the top candidate's: OPE cannot tell them from it."""
    ranking = rank(entries, estimator, rule)
    if not ranking:
        return []
    by = {e["name"]: e["ope"][estimator] for e in entries if e["name"] in ranking}
    top = by[ranking[0]]
    return [n for n in ranking if by[n]["ci_high"] >= top["ci_low"] and by[n]["ci_low"] <= top["ci_high"]]


def verdict(entries: list[dict], selected: str | None, confidence: float = 0.95,
            key: str = "discounted_mean") -> dict | None:
    """The pick against the ground truth, with the rollouts' standard errors.

    ``regret`` = truth(best) - truth(pick), with a normal interval from the two standard errors
    (``<key>`` and ``<key>_se`` of each entry's ``ground_truth``). ``ground_truth_ties`` are the
    candidates whose truth interval overlaps the best's. The verdict is ``matches`` (the pick is
    the best), ``within noise of the best`` (the regret's interval contains 0), or ``does not match``.
    """
    truth = {e["name"]: e["ground_truth"] for e in entries if e["status"] == "finished" and e.get("ground_truth")}
    if not truth or selected not in truth:
        return None
    z = z_value(confidence)
    se = lambda n: truth[n].get(f"{key.removesuffix('_mean')}_se", 0.0)  # noqa: E731
    best = max(truth, key=lambda n: truth[n][key])
    regret = truth[best][key] - truth[selected][key]
    half = 0.0 if selected == best else z * (se(best) ** 2 + se(selected) ** 2) ** 0.5
    ties = [n for n in sorted(truth, key=lambda n: truth[n][key], reverse=True)
            if truth[n][key] + z * se(n) >= truth[best][key] - z * se(best)]
    word = "matches" if selected == best else "within noise of the best" if regret - half <= 0 else "does not match"
    return {"best": best, "verdict": word, "confidence": confidence, "truth": f"ground_truth.{key}",
            "regret": {"value": regret, "ci_low": regret - half, "ci_high": regret + half},
            "ground_truth_ties": ties}


def p_best(
    replicates,  # (C, B): replicate b of candidate c, paired across candidates (rlformulate.ope.replicates)
) -> np.ndarray:  # (C,)
    """The probability that each of C candidates is best: the share of the B paired replicates in which it is highest.

    A replicate in which m candidates tie for the highest value gives each of them 1/m, so the
    probabilities sum to 1. The replicates must be paired: column b holds every candidate's value
    under the same resample (``rlformulate.ope.replicates.paired_replicates``).
    """
    r = np.asarray(replicates, dtype=np.float64)
    if r.ndim != 2 or r.shape[0] == 0 or r.shape[1] == 0:
        raise ValueError(f"p_best needs a (C, B) replicate matrix with C, B >= 1; got shape {r.shape}")
    if not np.isfinite(r).all():
        raise ValueError("p_best: the replicates hold a NaN or an infinity")
    top = r == r.max(axis=0, keepdims=True)  # (C, B): the candidates highest in replicate b
    return (top / top.sum(axis=0, keepdims=True)).mean(axis=1)


def p_best_text(result: dict) -> str:
    """``"S_orig is best with probability 0.83"`` for the selected candidate, or "" when it has no P(best)."""
    est = result.get("selection_rule", "argmax:fqe").split(":", 1)[-1]
    by = {e["name"]: e for e in result.get("candidates", [])}
    p = ((by.get(result.get("selected")) or {}).get("ope") or {}).get(est, {}).get("p_best")
    return "" if p is None else f"{result['selected']} is best with probability {p:.2f}"


def verdict_text(result: dict) -> str:
    """The OPE pick against the ground-truth best, with the regret and its interval when they differ.

    With P(best) in the result (state-space studies), it ends with e.g. "; S_orig is best with probability 0.83".
    """
    said = _verdict_words(result)
    chance = p_best_text(result)
    return f"{said}; {chance}" if chance else said


def _verdict_words(result: dict) -> str:
    v = result.get("verdict")
    if not v:  # a result.json from before the tie-aware verdict
        return "the OPE pick " + ("matches" if result.get("selection_matches_ground_truth") else "does NOT match") + " it"
    if v["verdict"] == "matches":
        return "the OPE pick matches it"
    r = v["regret"]
    regret = f"regret {r['value']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}], {100 * v['confidence']:g}% CI"
    if v["verdict"] == "within noise of the best":
        return f"the OPE pick {result['selected']} is within noise of the best ({regret})"
    return f"the OPE pick does NOT match it ({regret})"
