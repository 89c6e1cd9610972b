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
