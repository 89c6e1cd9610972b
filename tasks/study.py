"""Thin Prefect tasks around library calls. They pass handles (paths, ids, configs), never torch objects."""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.cache_policies import NO_CACHE

from rlformulate import sources, study, tracking
from rlformulate.config.study import DatasetConfig, StudyConfig


def _collect_cache_key(context, parameters) -> str | None:
    """Cached by collect config; a deleted or rewritten table is collected again."""
    cfg: DatasetConfig = parameters["dataset"]
    path = sources.dataset_path(cfg, Path(parameters["cache_root"]))
    if not path.is_file():
        return None
    return f"{sources.collect_key(cfg) if cfg.source != 'file' else path}-{path.stat().st_mtime_ns}"


@task(name="collect-dataset", cache_key_fn=_collect_cache_key, persist_result=True)
def collect_dataset(dataset: DatasetConfig, cache_root: str, show_progress: bool = True) -> str:
    return str(sources.ensure_dataset(dataset, Path(cache_root), show_progress))


@task(name="open-study", cache_policy=NO_CACHE)
def open_study(config: StudyConfig, dataset_path: str, tracking_uri: str, artifact_root: str | None) -> dict:
    """Check the plan against the dataset, then start the MLflow parent run."""
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    plan = study.plan_study(config, dataset)
    exp = tracking.get_or_create_experiment(tracking_uri, config.name, artifact_root)
    from prefect.runtime import flow_run

    parent = tracking.start_run(
        tracking_uri, exp, run_name=f"{config.name}/{flow_run.name or 'run'}",
        tags={"rlformulate.study": config.name, "rlformulate.kind": config.kind,
              "prefect.flow_run_id": str(flow_run.id or "")},
    )
    tracking.log_params(tracking_uri, parent, {
        "dataset.fingerprint": dataset.fingerprint, "dataset.path": dataset_path,
        "union_features": ",".join(plan.union.columns), "candidates": ",".join(plan.spaces),
        "gamma": config.gamma, "seed": config.seed,
    })
    tracking.log_dict(tracking_uri, parent, config.model_dump(mode="json", by_alias=True), "config.json")
    return {"tracking_uri": tracking_uri, "experiment_id": exp, "parent_run_id": parent,
            "union_features": plan.union.columns}


@task(name="evaluate-candidate", task_run_name="evaluate-{name}", cache_policy=NO_CACHE)
def evaluate_candidate(name: str, config: StudyConfig, dataset_path: str, mlflow_info: dict, work_dir: str) -> dict:
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    handle = study.TrackingHandle(mlflow_info["tracking_uri"], mlflow_info["experiment_id"], mlflow_info["parent_run_id"])
    return study.evaluate_candidate(config, name, dataset, handle, Path(work_dir))
