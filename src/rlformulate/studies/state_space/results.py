"""Fan-in of a state-space study: rank by the OPE estimate, compare with ground truth, record, write ``result.json``."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from rlformulate import tracking
from rlformulate.data.table import LoggedDataset
from rlformulate.evaluation.selection import (
    estimate_columns,
    ope_ties,
    p_best,
    rank,
    rank_by_ground_truth,
    selection_metric,
    selection_rule,
    verdict,
)
from rlformulate.ope.replicates import PairedReplicates
from rlformulate.plotting import plot_estimates, plot_utilization_shares
from rlformulate.runs.fan_in import (
    close_record,
    log_plot,
    log_training_curves,
    open_record,
    register_champion,
    table_note,
)
from rlformulate.studies.state_space.config import StudyConfig
from rlformulate.studies.state_space.report import render_state_space

LOG = logging.getLogger("rlformulate")
P_BEST_METRIC = "ope.p_best"


def with_p_best(entries: list[dict], estimator: str = "fqe") -> tuple[list[dict], int | None]:
    """The entries with ``ope.<estimator>.p_best`` for every finished candidate, and without their replicates.

    P(best) is computed among the finished candidates from the paired replicates each one's
    assessment drew (``fqe_replicates``, ``rlformulate.ope.replicates``); the replicates are left
    out of the returned entries (``result.json`` keeps the probabilities, not B floats per
    candidate). When a finished candidate has none, or they were drawn with other indices (another
    seed, K, n0 or B), no candidate gets P(best): a share of replicates that are not paired is no
    probability. Returns (entries, B, or None when P(best) was not computed).
    """
    finished = [e for e in entries if e["status"] == "finished" and estimator in (e.get("ope") or {})]
    reps = [PairedReplicates.from_dict(e["fqe_replicates"]) for e in finished if e.get("fqe_replicates")]
    schemes = {r.scheme() for r in reps}
    probs: dict[str, float] = {}
    if finished and len(reps) == len(finished) and len(schemes) == 1:
        probs = {e["name"]: float(p) for e, p in zip(finished, p_best(np.array([r.values for r in reps])))}
    elif finished:
        LOG.warning("P(best) is not computed: %d of %d finished candidates have paired replicates (%d scheme(s))",
                    len(reps), len(finished), len(schemes))
    out = []
    for e in entries:
        e = {k: v for k, v in e.items() if k != "fqe_replicates"}
        if e["name"] in probs:
            e["ope"] = {**e["ope"], estimator: {**e["ope"][estimator], "p_best": probs[e["name"]]}}
        out.append(e)
    return out, (len(reps[0].values) if probs else None)


def build_result(
    cfg: StudyConfig,
    entries: list[dict],
    dataset: LoggedDataset,
    mlflow_info: dict,
    prefect_info: dict,
    union_features: list[str],
) -> dict:
    est, rule = cfg.selection.estimator, cfg.selection.rule
    entries, replicates = with_p_best(entries, est)
    ranking = rank(entries, est, rule)
    gt_ranking = rank_by_ground_truth(entries)
    selected = ranking[0] if ranking else None
    gt_selected = gt_ranking[0] if gt_ranking else None
    return {
        "study": cfg.name,
        "kind": cfg.kind,
        "dataset": dataset.summary(),
        "mlflow": mlflow_info,
        "prefect": prefect_info,
        "gamma": cfg.gamma,
        "union_features": union_features,
        "candidates": entries,
        "ranking": ranking,
        "selected": selected,
        "selection_rule": selection_rule(est, rule),
        "ground_truth_ranking": gt_ranking,
        "ground_truth_selected": gt_selected,
        "selection_matches_ground_truth": (selected == gt_selected) if gt_selected else None,
        "verdict": verdict(entries, selected, cfg.ope.bootstrap.confidence),
        "ope_ties": ope_ties(entries, est, rule),
        "p_best_replicates": replicates,
        "config": cfg.model_dump(mode="json", by_alias=True),
    }


def record_selection(result: dict, out_dir: Path, register: bool = True) -> dict:
    """Tag the parent run, log ranking and plot, register the champion, close the parent run."""
    rule, _, est = result["selection_rule"].partition(":")
    uri, parent, failed = open_record(result, estimate_columns([est]) + [P_BEST_METRIC], selection_metric(est, rule))
    for e in result["candidates"]:  # P(best) is known only now, among the finished candidates
        p = (e.get("ope") or {}).get(est, {}).get("p_best")
        if e["status"] == "finished" and e.get("mlflow_run_id") and p is not None:
            tracking.log_metrics(uri, e["mlflow_run_id"], {P_BEST_METRIC: p})
    tracking.log_dict(
        uri, parent,
        {"ranking": result["ranking"], "ground_truth_ranking": result["ground_truth_ranking"]},
        "ranking.json",
    )
    if any(e["status"] == "finished" for e in result["candidates"]):
        log_plot(result, plot_estimates(result, out_dir / "ope_vs_ground_truth.png"))
        log_plot(result, plot_utilization_shares(result["candidates"], f"{result['study']}: state utilization",
                                                 out_dir / "state_utilization.png"))
        log_training_curves(result, ["cql.loss", "fqe.loss", "fqe.initial_value"], out_dir)
    if result["selection_matches_ground_truth"] is not None:
        tracking.log_metrics(uri, parent, {"selection_matches_ground_truth": float(result["selection_matches_ground_truth"])})
    if register:
        register_champion(result)
    return close_record(result, out_dir, failed, table_note(render_state_space, result))
