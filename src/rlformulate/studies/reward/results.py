"""Fan-in of a reward study: rank by separation, validate by rollouts, record the selection, write ``result.json``."""

from __future__ import annotations

from pathlib import Path

from rlformulate import tracking
from rlformulate.data.table import LoggedDataset
from rlformulate.runs.fan_in import (
    close_record,
    log_training_curves,
    open_record,
    register_champion,
    table_note,
)
from rlformulate.studies.reward.config import RewardStudyConfig
from rlformulate.studies.reward.report import render_reward


def _defined(value) -> bool:
    """A separation value that can be ranked: not None (undefined, e.g. Cohen's d of constant values), not NaN."""
    return value is not None and value == value


def rank_by_separation(entries: list[dict], metric: str = "mean_difference") -> list[str]:
    """Names of finished reward candidates, most separating first; those whose ``metric`` is undefined last."""
    done = [e for e in entries if e["status"] == "finished" and e.get("separation")]
    defined = [e for e in done if _defined(e["separation"][metric])]
    return [e["name"] for e in sorted(defined, key=lambda e: e["separation"][metric], reverse=True)] + \
        [e["name"] for e in done if not _defined(e["separation"][metric])]


def select_by_separation(entries: list[dict], ranking: list[str], metric: str) -> str | None:
    """The first of ``ranking`` whose ``metric`` is defined: an undefined separation selects nothing."""
    sep = {e["name"]: e["separation"] for e in entries if e.get("separation")}
    return next((n for n in ranking if _defined(sep[n][metric])), None)


def validation_summary(entries: list[dict], selected: str | None) -> dict:
    """Does the most separating reward also train the best policy (by the task's true return)?"""
    done = [e for e in entries if e["status"] == "finished" and e.get("ground_truth")]
    ranking = [e["name"] for e in sorted(done, key=lambda e: e["ground_truth"]["return_mean"], reverse=True)]
    best = ranking[0] if ranking else None
    return {"metric": "ground_truth.return_mean (the task's true return)", "ranking": ranking, "best": best,
            "selected_yields_best_policy": (selected == best) if best and selected else None}


def build_reward_result(cfg: RewardStudyConfig, entries: list[dict], dataset: LoggedDataset, mlflow_info: dict,
                        prefect_info: dict, state_features: list[str], policies: dict) -> dict:
    metric = cfg.selection.metric
    ranking = rank_by_separation(entries, metric)
    selected = select_by_separation(entries, ranking, metric)
    return {
        "study": cfg.name, "kind": cfg.kind, "dataset": dataset.summary(), "mlflow": mlflow_info,
        "prefect": prefect_info, "gamma": cfg.gamma,
        "state": {"name": cfg.state.name, "features": state_features},
        "policies": policies,
        "candidates": entries, "ranking": ranking, "selected": selected,
        "selection_rule": f"{cfg.selection.rule}:{metric}",
        "validation": validation_summary(entries, selected) if cfg.validation.enabled else None,
        "config": cfg.model_dump(mode="json", by_alias=True),
    }


def record_reward_selection(result: dict, out_dir: Path, register: bool = True) -> dict:
    """Tag the parent run with the winner, log the ranking, register the winner's validation policy, close."""
    metric = result["selection_rule"].partition(":")[2]
    columns = [f"sep.{m}" for m in ("mean_difference", "mean_difference_ci_low", "mean_difference_ci_high", "js", "kl",
                                    "cohens_d")] + ["ope.fqe_good.value", "ope.fqe_bad.value", "gt.return_mean"]
    uri, parent, failed = open_record(result, columns, f"sep.{metric}")
    tracking.log_dict(uri, parent, {"ranking": result["ranking"], "validation": result["validation"],
                                    "policies": result["policies"]}, "ranking.json")
    val = result["validation"]
    if val and val["selected_yields_best_policy"] is not None:
        hit = float(val["selected_yields_best_policy"])
        tracking.log_metrics(uri, parent, {"validation.selected_yields_best_policy": hit})
    for e in result["candidates"]:  # the good and bad value distributions of each reward, on the parent too
        if e.get("plot") and Path(e["plot"]).is_file():
            tracking.log_artifact(uri, parent, e["plot"], "separation")
    log_training_curves(result, ["fqe_good.initial_value", "fqe_bad.initial_value", "cql.loss"], out_dir)
    if register:
        register_champion(result)
    return close_record(result, out_dir, failed, table_note(render_reward, result))
