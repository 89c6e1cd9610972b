"""Ranking and selection among finished candidates."""

from __future__ import annotations


def score(entry: dict, estimator: str, rule: str) -> float:
    est = entry["ope"][estimator]
    return est["ci_low"] if rule == "lower_bound" else est["value"]


def rank(entries: list[dict], estimator: str = "fqe", rule: str = "argmax") -> list[str]:
    """Names of finished candidates, best first, by the OPE estimate (or its lower bound)."""
    done = [e for e in entries if e["status"] == "finished" and estimator in e.get("ope", {})]
    return [e["name"] for e in sorted(done, key=lambda e: score(e, estimator, rule), reverse=True)]


def rank_by_ground_truth(entries: list[dict], key: str = "discounted_mean") -> list[str]:
    done = [e for e in entries if e["status"] == "finished" and e.get("ground_truth")]
    return [e["name"] for e in sorted(done, key=lambda e: e["ground_truth"][key], reverse=True)]


def selection_rule(estimator: str, rule: str) -> str:
    return f"{rule}:{estimator}"


def selection_metric(estimator: str, rule: str) -> str:
    """The MLflow metric ``rank`` orders by: ``ope.<estimator>.value``, or ``.ci_low`` for the lower bound."""
    return f"ope.{estimator}.{'ci_low' if rule == 'lower_bound' else 'value'}"


def estimate_columns(estimators: list[str]) -> list[str]:
    """The metrics users sort candidates by, named alike in every study kind."""
    return [f"ope.{e}.{q}" for e in estimators for q in ("value", "ci_low", "ci_high")] + [
        "gt.discounted_mean", "gt.return_mean"]
