"""Fan-in of a state-space study: rank by the OPE estimate, compare with ground truth, record, write ``result.json``."""

from __future__ import annotations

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


def build_result(
    cfg: StudyConfig,
    entries: list[dict],
    dataset: LoggedDataset,
    mlflow_info: dict,
    prefect_info: dict,
    union_features: list[str],
) -> dict:
    est, rule = cfg.selection.estimator, cfg.selection.rule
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
        "config": cfg.model_dump(mode="json", by_alias=True),
    }


def record_selection(result: dict, out_dir: Path, register: bool = True) -> dict:
    """Tag the parent run, log ranking and plot, register the champion, close the parent run."""
    rule, _, est = result["selection_rule"].partition(":")
    uri, parent, failed = open_record(result, estimate_columns([est]), selection_metric(est, rule))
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
