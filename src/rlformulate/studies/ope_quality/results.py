"""Fan-in of an OPE-quality study: score every estimator against ground truth, record, write ``result.json``."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from rlformulate import tracking
from rlformulate.data.table import LoggedDataset
from rlformulate.evaluation.selection import (
    estimate_columns,
    ope_ties,
    rank,
    rank_by_ground_truth,
    selection_metric,
    selection_rule,
    verdict,
)
from rlformulate.files import write_atomic
from rlformulate.ope.estimators import get_estimator
from rlformulate.ope.quality import DOPE_METRICS, METRICS, estimator_quality
from rlformulate.plotting import plot_estimates_vs_truth
from rlformulate.runs.fan_in import (
    close_record,
    log_plot,
    log_training_curves,
    open_record,
    recorded,
    table_note,
)
from rlformulate.studies.ope_quality.config import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.report import TRUTH, render_ope_quality
from rlformulate.studies.ope_quality.truth import attach_given_truth, graded_entries


def quality_summary(entries: list[dict], estimators: list[str], relative_error_floor: float = 1.0) -> dict:
    """Per estimator, its quality over the finished policies that have ground truth and its estimate.

    Each estimator is graded against the truth of the policy it estimates: ``dm`` against the
    greedy policy's rollouts (``ground_truth``), the importance-weighted ones against the
    epsilon-soft policy's (``ground_truth_soft``) where they were rolled out. Besides the five
    metrics and DOPE's (normalized regret@1 and @5, interval coverage, ``rlformulate.ope.quality``): ``n_policies``, ``top_pick``, ``true_best``, ``against`` (which truth), and the regret
    of the lower-bound rule (``regret_at_1_lower_bound``: the pick by ``ci_low`` instead of the value).
    """
    out = {}
    for est in estimators:
        soft = get_estimator(est).importance_weighted and any(e.get("ground_truth_soft") for e in entries)
        key = "ground_truth_soft" if soft else "ground_truth"
        done = [e for e in entries if e["status"] == "finished" and e.get(key) and est in e.get("ope", {})]
        if not done:
            continue
        names = [e["name"] for e in done]
        truth = [e[key][TRUTH] for e in done]
        ends = [[e["ope"][est].get(k) for e in done] for k in ("ci_low", "ci_high")]
        ends = ends if all(x is not None for x in ends[0] + ends[1]) else [None, None]  # coverage needs every interval
        q = estimator_quality([e["ope"][est]["value"] for e in done], truth, names, relative_error_floor,
                              *ends).to_dict()
        lower = estimator_quality([e["ope"][est]["ci_low"] for e in done], truth, names, relative_error_floor)
        out[est] = {**q, "regret_at_1_lower_bound": lower.regret_at_1, "top_pick_lower_bound": lower.top_pick,
                    "against": f"{key}.{TRUTH}"}
    return out


def build_quality_result(cfg: OPEQualityStudyConfig, entries: list[dict], dataset: LoggedDataset, mlflow_info: dict,
                         prefect_info: dict, state_features: list[str], behavior: dict) -> dict:
    est, rule = cfg.selection.estimator, cfg.selection.rule
    entries = attach_given_truth(cfg, entries)
    graded = graded_entries(entries)  # a given truth (``truth``) is graded against as rollouts would be
    ranking = rank(entries, est, rule)
    gt_ranking = rank_by_ground_truth(graded, TRUTH)
    selected = ranking[0] if ranking else None
    gt_selected = gt_ranking[0] if gt_ranking else None
    quality = quality_summary(graded, cfg.ope.estimators, cfg.quality.relative_error_floor)
    judged = verdict(graded, selected, cfg.ope.bootstrap.confidence, TRUTH)
    if cfg.truth is not None:
        quality = {e: {**q, "against": f"given_truth.{TRUTH}"} for e, q in quality.items()}
        judged = judged and {**judged, "truth": f"given_truth.{TRUTH}"}
    return {
        "study": cfg.name, "kind": cfg.kind, "dataset": dataset.summary(), "mlflow": mlflow_info,
        "prefect": prefect_info, "gamma": cfg.gamma,
        "state": {"name": cfg.state.name, "features": state_features},
        "estimators": list(cfg.ope.estimators),
        "target_policy": {"epsilon": cfg.ope.epsilon, "clip": cfg.ope.clip,
                          "note": "dm values the greedy policy; the IS family its epsilon-soft version"},
        "behavior": behavior,
        "candidates": entries, "ranking": ranking, "selected": selected, "selection_rule": selection_rule(est, rule),
        "ground_truth_ranking": gt_ranking, "ground_truth_selected": gt_selected,
        "selection_matches_ground_truth": (selected == gt_selected) if gt_selected and selected else None,
        "verdict": judged,
        "ope_ties": ope_ties(entries, est, rule),
        "quality": quality,
        "quality_against": {est: q["against"] for est, q in quality.items()},
        **({"truth": cfg.truth.model_dump(mode="json")} if cfg.truth is not None else {}),
        "config": cfg.model_dump(mode="json", by_alias=True),
    }


def write_ope_table(result: dict, path: Path) -> Path:
    """The paper's table as CSV: one row per ground truth / estimator, one column per policy."""
    entries = result["candidates"]
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(["row", "quantity"] + [e["name"] for e in entries])
    for key, label in ((TRUTH, "ground truth (discounted)"), ("return_mean", "ground truth (undiscounted)")):
        w.writerow([label, "value"] + [(e.get("ground_truth") or {}).get(key, "") for e in entries])
    for est in result["estimators"]:
        for q in ("value", "ci_low", "ci_high", "ess"):
            w.writerow([est, q] + [(e.get("ope") or {}).get(est, {}).get(q, "") for e in entries])
    return write_atomic(path, buf.getvalue())


def record_quality(result: dict, out_dir: Path) -> dict:
    """Tag the parent run, log the quality metrics and tables, write ``result.json``, close the parent run."""
    rule, _, est = result["selection_rule"].partition(":")
    uri, parent, failed = open_record(result, estimate_columns(result["estimators"]), selection_metric(est, rule))
    metrics = {f"quality.{est}.{m}": q[m] for est, q in result["quality"].items()
               for m in (*METRICS, *DOPE_METRICS, "regret_at_1_lower_bound") if q.get(m) is not None}
    if result["selection_matches_ground_truth"] is not None:
        metrics["selection_matches_ground_truth"] = float(result["selection_matches_ground_truth"])
    tracking.log_metrics(uri, parent, metrics)
    tracking.log_dict(uri, parent, {"quality": result["quality"], "ranking": result["ranking"],
                                    "ground_truth_ranking": result["ground_truth_ranking"]}, "quality.json")
    tracking.log_artifact(uri, parent, str(write_ope_table(result, out_dir / "ope_table.csv")))
    graded = {**result, "candidates": graded_entries(result["candidates"])}
    if any(e["status"] == "finished" and e.get("ground_truth") for e in graded["candidates"]):
        log_plot(result, plot_estimates_vs_truth(graded, out_dir / "estimates_vs_truth.png", TRUTH))
    log_training_curves(result, ["fqe.loss", "fqe.initial_value"], out_dir)
    text = recorded(render_ope_quality, result, width=200).export_text()  # the artifact and the run's description
    write_atomic(out_dir / "ope_quality.txt", text)
    tracking.log_artifact(uri, parent, str(out_dir / "ope_quality.txt"))
    return close_record(result, out_dir, failed, table_note(render_ope_quality, result, text))
