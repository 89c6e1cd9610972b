"""Fan-in: rank the candidates, record the selection in MLflow, write ``result.json``."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from rlformulate import tracking
from rlformulate.config.study import StudyConfig
from rlformulate.data import LoggedDataset
from rlformulate.report import plot_estimates
from rlformulate.selection import rank, rank_by_ground_truth, selection_rule


def write_json_atomic(obj: dict, path: Path) -> Path:
    """Write JSON so that readers never see a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(obj, fh, indent=2)
    os.replace(tmp, path)
    return path


def build_result(
    cfg: StudyConfig,
    entries: list[dict],
    dataset: LoggedDataset,
    mlflow_info: dict,
    flow_run_id: str | None,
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
        "prefect": {"flow_run_id": flow_run_id},
        "gamma": cfg.gamma,
        "union_features": union_features,
        "candidates": entries,
        "ranking": ranking,
        "selected": selected,
        "selection_rule": selection_rule(est, rule),
        "ground_truth_ranking": gt_ranking,
        "ground_truth_selected": gt_selected,
        "selection_matches_ground_truth": (selected == gt_selected) if gt_selected else None,
        "config": cfg.model_dump(mode="json", by_alias=True),
    }


def open_record(result: dict) -> tuple[str, str, list[str]]:
    """Tag the parent run with the selection (and any failed candidates); returns (uri, parent run, failed)."""
    uri, parent = result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"]
    failed = [e["name"] for e in result["candidates"] if e["status"] == "failed"]
    tags = {"rlformulate.selected": str(result["selected"]), "rlformulate.selection_rule": result["selection_rule"]}
    if failed:
        tags["rlformulate.failed_candidates"] = ",".join(failed)
    tracking.set_tags(uri, parent, tags)
    return uri, parent, failed


def register_champion(result: dict) -> None:
    """Register the selected candidate's policy as ``<study>-policy@champion``, if it has one.

    A winning random baseline (or a candidate without a saved policy) registers nothing.
    """
    winner = next((e for e in result["candidates"] if e["name"] == result["selected"]), None)
    if winner and winner.get("policy_dir") and (Path(winner["policy_dir"]) / "policy.d3").is_file():
        uri, name = result["mlflow"]["tracking_uri"], f"{result['study']}-policy"
        version = tracking.register_policy(uri, winner["mlflow_run_id"], Path(winner["policy_dir"]), name)
        result["champion"] = {"model": name, "alias": "champion", "version": str(version)}


def close_record(result: dict, out_dir: Path, failed: list[str]) -> dict:
    """Write ``result.json`` (and log it), end the parent run, mark the execution record complete."""
    from rlformulate.session import update_record

    uri, parent = result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"]
    write_json_atomic(result, out_dir / "result.json")
    tracking.log_artifact(uri, parent, str(out_dir / "result.json"))
    tracking.end_run(uri, parent, "FAILED" if failed else "FINISHED")
    update_record(out_dir, status="incomplete" if failed else "complete")
    return result


def record_selection(result: dict, out_dir: Path, register: bool = True) -> dict:
    """Tag the parent run, log ranking and plot, register the champion, close the parent run."""
    uri, parent, failed = open_record(result)
    tracking.log_dict(
        uri, parent,
        {"ranking": result["ranking"], "ground_truth_ranking": result["ground_truth_ranking"]},
        "ranking.json",
    )
    if any(e["status"] == "finished" for e in result["candidates"]):
        plot = plot_estimates(result, out_dir / "ope_vs_ground_truth.png")
        tracking.log_artifact(uri, parent, str(plot))
    if result["selection_matches_ground_truth"] is not None:
        tracking.log_metrics(uri, parent, {"selection_matches_ground_truth": float(result["selection_matches_ground_truth"])})
    if register:
        register_champion(result)
    return close_record(result, out_dir, failed)
