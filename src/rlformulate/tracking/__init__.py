"""MLflow: runs, the d3rlpy logger adapter, the model registry, and the candidate recorder.

This package is the only part of the library that imports mlflow. Every function takes an
explicit tracking URI and run id: MLflow's fluent "active run" is thread-local and its tracking
URI is process-global, while these functions are called from worker threads and processes.
The registry URI is always the tracking URI.
"""

from rlformulate.tracking.adapter import MLflowAdapter, MLflowAdapterFactory
from rlformulate.tracking.models import download_policy
from rlformulate.tracking.recorder import MLflowRecorder, NullRecorder
from rlformulate.tracking.registry import PolicyModel, drop_alias, register_policy
from rlformulate.tracking.runs import (
    artifact_location,
    child_runs,
    copy_run,
    download_artifacts,
    end_run,
    flatten_params,
    get_or_create_experiment,
    get_run_info,
    load_dict,
    log_artifact,
    log_dataset,
    log_dict,
    log_figure,
    log_metrics,
    log_params,
    metric_histories,
    reopen_run,
    retry_locked,
    run_exists,
    runs_tagged,
    set_tags,
    start_run,
)
from rlformulate.tracking.views import (
    compare_url,
    experiment_url,
    share_view,
    study_experiments,
)

__all__ = [
    "MLflowAdapter", "retry_locked", "run_exists", "MLflowAdapterFactory", "MLflowRecorder", "NullRecorder", "PolicyModel", "artifact_location", "child_runs", "copy_run", "end_run",
    "download_policy", "compare_url", "experiment_url", "share_view", "log_dataset", "study_experiments", "download_artifacts", "metric_histories",
    "drop_alias", "flatten_params", "get_or_create_experiment", "get_run_info", "load_dict", "log_artifact", "log_dict", "log_figure",
    "log_metrics", "log_params", "register_policy", "reopen_run", "runs_tagged", "set_tags", "start_run",
]  # fmt: skip
