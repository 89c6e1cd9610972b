"""A seed sweep of a state-space study, as plain functions (no Prefect): what varies, and how often the pick is right.

``rlformulate sweep CONFIG --seeds 0-9`` runs the study once per seed (``rlformulate.flows.sweep``).
This module holds what does not need Prefect: the seed list, the overrides of one seed, and the
summary of the seeds' ``result.json`` files:

- how often each candidate was picked;
- how often the pick was within noise of the ground truth's best (``rlformulate.evaluation.selection.verdict``:
  ``matches`` or ``within noise of the best``);
- the regret per seed, with its interval, and its distribution (mean, median, max);
- the Spearman rank correlation of the OPE estimates against the discounted ground truth, per seed;
- DOPE's metrics (Fu et al. 2021; ``rlformulate.ope.quality``), per seed and across seeds: the
  pick's normalized regret@1, (truth of the best - truth of the pick) / (truth of the best - truth
  of the worst), the mean absolute error, and the coverage of the OPE intervals (the share of
  (candidate, seed) cases whose interval holds the discounted truth, pooled over the seeds).
"""

from __future__ import annotations

import re

import numpy as np
from rich.console import Console
from rich.table import Table

from rlformulate.config.load import ConfigError
from rlformulate.evaluation.selection import score
from rlformulate.ope import quality

_SEEDS = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+))?\s*$")


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"`` or ``"0,2,5-7"`` -> sorted distinct seeds. Raises ConfigError naming the bad part."""
    seeds: set[int] = set()
    for part in str(text).split(","):
        m = _SEEDS.match(part)
        if not m:
            raise ConfigError(f"--seeds {text!r}: {part.strip()!r} is not a seed or a range like 0-9")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if hi < lo:
            raise ConfigError(f"--seeds {text!r}: the range {lo}-{hi} is empty")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def varied_keys(cfg, vary_data: bool) -> list[str]:
    """The config keys a seed sets: the study's ``seed`` always; ``dataset.collect.seed`` with ``--vary-data``."""
    if cfg.kind != "state_space":
        raise ConfigError(f"kind {cfg.kind!r}: a sweep summarizes state-space studies (their pick and regret)")
    if not vary_data:
        return ["seed"]
    if getattr(cfg.dataset, "collect", None) is None:
        raise ConfigError(f"--vary-data: dataset.source {cfg.dataset.source!r} has no collect.seed to vary")
    return ["seed", "dataset.collect.seed"]


def seed_overrides(keys: list[str], seed: int) -> list[str]:
    return [f"{k}={seed}" for k in keys]


def spearman(result: dict) -> float | None:
    """Rank correlation of the selection estimator's values against the discounted truth, over finished candidates."""
    est = result.get("selection_rule", "argmax:fqe").split(":")[-1]
    pairs = [(c["ope"][est]["value"], c["ground_truth"]["discounted_mean"]) for c in result["candidates"]
             if c["status"] == "finished" and c.get("ground_truth") and est in (c.get("ope") or {})]
    ope, truth = zip(*pairs) if pairs else ((), ())
    return quality.spearman(ope, truth)  # None where undefined (fewer than 2 values, a constant side, a NaN)


def dope_metrics(result: dict) -> dict:
    """DOPE's metrics of one seed's study over its finished candidates with ground truth (None where there are none).

    ``normalized_regret_at_1`` is that of the study's pick (by its selection rule); ``covered`` of
    ``graded`` candidates have an OPE interval that holds the discounted truth (``coverage`` their share).
    """
    rule, _, est = result.get("selection_rule", "argmax:fqe").partition(":")
    done = [c for c in result["candidates"]
            if c["status"] == "finished" and c.get("ground_truth") and est in (c.get("ope") or {})]
    if not done:
        return {"normalized_regret_at_1": None, "mean_abs_error": None, "coverage": None, "covered": 0, "graded": 0}
    truth = [c["ground_truth"]["discounted_mean"] for c in done]
    share, held = quality.interval_coverage([c["ope"][est]["ci_low"] for c in done], [c["ope"][est]["ci_high"] for c in done],
                                    truth)
    return {"normalized_regret_at_1": quality.normalized_regret_at_k([score(c, est, rule) for c in done], truth, 1),
            "mean_abs_error": float(np.mean([abs(c["ope"][est]["value"] - t) for c, t in zip(done, truth)])),
            "coverage": share, "covered": held, "graded": len(done)}


def seed_entry(seed: int, result: dict) -> dict:
    """One seed's row of ``sweep.json`` from its study's ``result.json``."""
    verdict = result.get("verdict") or {}
    finished = all(c["status"] == "finished" for c in result["candidates"])
    return {
        "seed": seed, "status": "finished" if finished else "incomplete",
        "parent_run_id": result["mlflow"]["parent_run_id"], "pick": result.get("selected"),
        "truth_best": verdict.get("best"), "verdict": verdict.get("verdict"), "regret": verdict.get("regret"),
        "spearman": spearman(result),
        **dope_metrics(result),
        "failed": [c["name"] for c in result["candidates"] if c["status"] != "finished"],
    }


def summarize(entries: list[dict]) -> dict:
    """The sweep's summary over its seeds' entries (failed seeds are counted, not averaged)."""
    done = [e for e in entries if e["status"] == "finished"]
    picks: dict[str, int] = {}
    for e in done:
        picks[e["pick"]] = picks.get(e["pick"], 0) + 1
    judged = [e for e in done if e["verdict"]]
    regrets = [e["regret"]["value"] for e in judged]
    rhos = [e["spearman"] for e in done if e["spearman"] is not None]
    return {
        "seeds": len(entries), "finished": len(done),
        "failed_seeds": [e["seed"] for e in entries if e["status"] != "finished"],
        "picked": dict(sorted(picks.items(), key=lambda kv: -kv[1])),
        "within_noise": sum(e["verdict"] in ("matches", "within noise of the best") for e in judged),
        "matches": sum(e["verdict"] == "matches" for e in judged), "judged": len(judged),
        "regret": ({"mean": float(np.mean(regrets)), "median": float(np.median(regrets)), "max": float(np.max(regrets))}
                   if regrets else None),
        "spearman": {"mean": float(np.mean(rhos)), "min": float(np.min(rhos))} if rhos else None,
        **dope_summary(done),
    }


def dope_summary(done: list[dict]) -> dict:
    """DOPE's metrics across the finished seeds: normalized regret@1 (mean, median, max), the mean absolute
    error (mean over seeds), and the intervals' coverage pooled over the (candidate, seed) cases.

    Seed entries written before these metrics (a reused ``sweep.json``) are left out of them.
    """
    nregrets = [e["normalized_regret_at_1"] for e in done if e.get("normalized_regret_at_1") is not None]
    errors = [e["mean_abs_error"] for e in done if e.get("mean_abs_error") is not None]
    covered, graded = sum(e.get("covered") or 0 for e in done), sum(e.get("graded") or 0 for e in done)
    return {
        "normalized_regret_at_1": ({"mean": float(np.mean(nregrets)), "median": float(np.median(nregrets)),
                                    "max": float(np.max(nregrets))} if nregrets else None),
        "mean_abs_error": {"mean": float(np.mean(errors))} if errors else None,
        "coverage": {"covered": covered, "cases": graded, "share": covered / graded} if graded else None,
    }


def render_sweep(sweep: dict, console: Console | None = None) -> None:
    """The per-seed table and the summary lines, as ``rlformulate sweep`` prints them."""
    console = console or Console()
    table = Table(title=f"{sweep['study']}: sweep over seeds (varies: {', '.join(sweep['varies'])})")
    numeric = ("seed", "Spearman", "norm. regret@1", "CI coverage")
    for col in ("seed", "status", "pick", "truth's best", "verdict", "regret [CI]", "Spearman", "norm. regret@1",
                "CI coverage"):
        table.add_column(col, justify="right" if col in numeric else "left")
    for e in sweep["entries"]:
        g = e.get("regret")
        regret = f"{g['value']:.2f} [{g['ci_low']:.2f}, {g['ci_high']:.2f}]" if g else "-"
        rho = "-" if e.get("spearman") is None else f"{e['spearman']:.2f}"
        status = e["status"] + (f" ({', '.join(e['failed'])})" if e.get("failed") else "")
        nregret = "-" if e.get("normalized_regret_at_1") is None else f"{e['normalized_regret_at_1']:.2f}"
        covered = f"{e['covered']}/{e['graded']}" if e.get("graded") else "-"
        table.add_row(str(e["seed"]), status, e.get("pick") or "-", e.get("truth_best") or "-", e.get("verdict") or "-",
                      regret, rho, nregret, covered)
    console.print(table)
    s = sweep["summary"]
    console.print("picked: " + ", ".join(f"{k} {v}/{s['finished']}" for k, v in s["picked"].items()))
    if s["judged"]:
        console.print(f"within noise of the truth's best: {s['within_noise']}/{s['judged']} seeds "
                      f"({s['matches']} exact); regret mean {s['regret']['mean']:.2f}, median "
                      f"{s['regret']['median']:.2f}, max {s['regret']['max']:.2f}")
    if s["spearman"]:
        console.print(f"Spearman (OPE vs truth): mean {s['spearman']['mean']:.2f}, min {s['spearman']['min']:.2f}")
    if s.get("normalized_regret_at_1"):
        g = s["normalized_regret_at_1"]
        console.print(f"normalized regret@1 (DOPE): mean {g['mean']:.2f}, median {g['median']:.2f}, max {g['max']:.2f}")
    if s.get("coverage"):
        c = s["coverage"]
        console.print(f"OPE intervals holding the discounted truth: {c['covered']}/{c['cases']} (candidate, seed) "
                      f"cases ({c['share']:.0%})" + (f"; mean absolute error {s['mean_abs_error']['mean']:.2f}"
                                                     if s.get("mean_abs_error") else ""))
    if s["failed_seeds"]:
        console.print(f"failed seeds: {s['failed_seeds']}; run the same sweep again to rerun only them")
