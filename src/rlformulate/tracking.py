"""MLflow runs, the d3rlpy logger adapter and the model registry.

This is the only library module that imports mlflow. Every function takes an
explicit tracking URI and run id: the fluent "active run" of MLflow is
thread-local and its tracking URI is process-global, while these functions are
called from worker threads. The registry URI is always the tracking URI.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping

import mlflow
import mlflow.pyfunc
import numpy as np
import pandas as pd
from mlflow.entities import Metric, Param, RunTag
from mlflow.exceptions import MlflowException
from mlflow.protos.databricks_pb2 import ALREADY_EXISTS, RESOURCE_ALREADY_EXISTS, ErrorCode

__all__ = [
    "MLflowAdapter", "MLflowAdapterFactory", "PolicyModel", "child_runs", "end_run",
    "flatten_params", "get_or_create_experiment", "log_artifact", "log_dict", "log_figure",
    "log_metrics", "log_params", "register_policy", "set_tags", "start_run",
]  # fmt: skip

MAX_PARAM_VALUE_LENGTH = 6000  # mlflow.utils.validation.MAX_PARAM_VAL_LENGTH
_BATCH_LIMITS = {"metrics": 1000, "params": 100, "tags": 100}  # per log_batch request
_SCALARS = (str, bool, int, float, np.generic, type(None))
_RUN_END_STATUSES = ("FINISHED", "FAILED", "KILLED")
PARENT_RUN_TAG = "mlflow.parentRunId"

# mlflow.models.Model.log resolves the process-global tracking URI; serialise it.
_GLOBAL_URI_LOCK = threading.Lock()
_EXISTS = {ErrorCode.Name(RESOURCE_ALREADY_EXISTS), ErrorCode.Name(ALREADY_EXISTS)}


def _client(tracking_uri: str) -> mlflow.MlflowClient:
    return mlflow.MlflowClient(tracking_uri=tracking_uri, registry_uri=tracking_uri)


def _log_batch(client: mlflow.MlflowClient, run_id: str, kind: str, entities: list) -> None:
    """``log_batch`` of ``kind`` ("metrics", "params" or "tags"), chunked within MLflow's limits."""
    size = _BATCH_LIMITS[kind]
    for i in range(0, len(entities), size):
        client.log_batch(run_id, **{kind: entities[i : i + size]})


def flatten_params(params: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Flatten nested params into dotted ``{key: str}`` pairs MLflow accepts.

    d3rlpy's ``{"type": t, "params": {...}}`` factories become ``key=t`` plus
    ``key.<param>`` entries. Lists of scalars are JSON-encoded; values that are
    neither scalars, lists of scalars nor mappings are skipped. Values are
    truncated to MLflow's 6000-character limit.
    """
    out: dict[str, str] = {}
    for key, value in params.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            if set(value) == {"type", "params"} and isinstance(value["params"], Mapping):
                out[name] = str(value["type"])
                out.update(flatten_params(value["params"], name))
            else:
                out.update(flatten_params(value, name))
            continue
        if isinstance(value, (list, tuple)) and all(isinstance(v, _SCALARS) for v in value):
            value = json.dumps([v.item() if isinstance(v, np.generic) else v for v in value])
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, _SCALARS):
            out[name] = str(value)[:MAX_PARAM_VALUE_LENGTH]
    return out


class MLflowAdapter:
    """d3rlpy ``LoggerAdapter`` that writes to one existing MLflow run.

    Metrics become ``{prefix}.{name}`` with ``step=epoch`` (d3rlpy counts epochs
    from 1); params become ``{prefix}.{key}``. Nothing is written to disk.
    """

    def __init__(self, tracking_uri: str, run_id: str, prefix: str):
        self._client = _client(tracking_uri)
        self._run_id = run_id
        self._prefix = prefix
        self._pending: list[Metric] = []

    def write_params(self, params: dict[str, Any]) -> None:
        flat = flatten_params(params, self._prefix)
        _log_batch(self._client, self._run_id, "params", [Param(k, v) for k, v in flat.items()])

    def before_write_metric(self, epoch: int, step: int) -> None:
        self._pending = []

    def write_metric(self, epoch: int, step: int, name: str, value: float) -> None:
        key = f"{self._prefix}.{name}"
        self._pending.append(Metric(key, float(value), int(time.time() * 1000), int(epoch)))

    def after_write_metric(self, epoch: int, step: int) -> None:
        _log_batch(self._client, self._run_id, "metrics", self._pending)
        self._pending = []

    def save_model(self, epoch: int, algo: Any) -> None: ...

    def watch_model(self, epoch: int, step: int) -> None: ...

    def close(self) -> None: ...


class MLflowAdapterFactory:
    """d3rlpy LoggerAdapterFactory: ``algo.fit(..., logger_adapter=MLflowAdapterFactory(...))``."""

    def __init__(self, tracking_uri: str, run_id: str, prefix: str):
        self.tracking_uri = tracking_uri
        self.run_id = run_id
        self.prefix = prefix

    def create(self, algo: Any, experiment_name: str, n_steps_per_epoch: int) -> MLflowAdapter:
        return MLflowAdapter(self.tracking_uri, self.run_id, self.prefix)


def get_or_create_experiment(
    tracking_uri: str, name: str, artifact_location: str | None = None
) -> str:
    """Id of the experiment ``name``, created (with ``artifact_location``) if new."""
    client = _client(tracking_uri)
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        try:
            return client.create_experiment(name, artifact_location=artifact_location)
        except MlflowException as e:  # another worker created it first
            if e.error_code not in _EXISTS:
                raise
            experiment = client.get_experiment_by_name(name)
            assert experiment is not None
    if experiment.lifecycle_stage == "deleted":
        raise ValueError(
            f"MLflow experiment {name!r} (id {experiment.experiment_id}) at {tracking_uri} is "
            "deleted. Restore it in the MLflow UI, or purge it with `mlflow gc`, then run again."
        )
    return experiment.experiment_id


def start_run(
    tracking_uri: str,
    experiment_id: str,
    run_name: str,
    tags: Mapping[str, Any],
    parent_run_id: str | None = None,
) -> str:
    """Create a RUNNING run and return its id; ``parent_run_id`` makes it a child run."""
    all_tags = {k: str(v) for k, v in tags.items()}
    if parent_run_id is not None:
        all_tags[PARENT_RUN_TAG] = parent_run_id
    run = _client(tracking_uri).create_run(experiment_id, tags=all_tags, run_name=run_name)
    return run.info.run_id


def log_params(tracking_uri: str, run_id: str, params: Mapping[str, Any]) -> None:
    """Log params, flattening nested mappings to dotted keys (see ``flatten_params``)."""
    entities = [Param(k, v) for k, v in flatten_params(params).items()]
    _log_batch(_client(tracking_uri), run_id, "params", entities)


def log_metrics(
    tracking_uri: str, run_id: str, metrics: Mapping[str, float], step: int = 0
) -> None:
    ts = int(time.time() * 1000)
    entities = [Metric(k, float(v), ts, int(step)) for k, v in metrics.items()]
    _log_batch(_client(tracking_uri), run_id, "metrics", entities)


def set_tags(tracking_uri: str, run_id: str, tags: Mapping[str, Any]) -> None:
    entities = [RunTag(k, str(v)) for k, v in tags.items()]
    _log_batch(_client(tracking_uri), run_id, "tags", entities)


def log_artifact(
    tracking_uri: str, run_id: str, local_path: str | Path, artifact_path: str | None = None
) -> None:
    """Upload a file or directory into the run's artifacts."""
    path = Path(local_path)
    client = _client(tracking_uri)
    upload = client.log_artifacts if path.is_dir() else client.log_artifact
    upload(run_id, str(path), artifact_path)


def log_dict(tracking_uri: str, run_id: str, obj: Any, artifact_file: str) -> None:
    """Write ``obj`` as JSON or YAML (by the extension of ``artifact_file``)."""
    _client(tracking_uri).log_dict(run_id, obj, artifact_file)


def log_figure(tracking_uri: str, run_id: str, fig: Any, artifact_file: str) -> None:
    _client(tracking_uri).log_figure(run_id, fig, artifact_file)


def end_run(tracking_uri: str, run_id: str, status: str = "FINISHED") -> None:
    if status not in _RUN_END_STATUSES:
        raise ValueError(f"end_run status must be one of {_RUN_END_STATUSES}, got {status!r}")
    _client(tracking_uri).set_terminated(run_id, status=status)


def child_runs(
    tracking_uri: str, experiment_id: str, parent_run_id: str, status: str | None = None
) -> list[dict[str, Any]]:
    """Children of ``parent_run_id`` (only those in ``status``, if given), oldest first,
    as dicts ``{run_id, run_name, status, tags, metrics}``."""
    query = f"tags.`{PARENT_RUN_TAG}` = '{parent_run_id}'"
    if status is not None:
        query += f" and attributes.status = '{status}'"
    client, order = _client(tracking_uri), ["attributes.start_time ASC"]
    out: list[dict[str, Any]] = []
    token = None
    while True:
        page = client.search_runs([experiment_id], query, order_by=order, page_token=token)
        out += [
            {"run_id": r.info.run_id, "run_name": r.info.run_name, "status": r.info.status,
             "tags": dict(r.data.tags), "metrics": dict(r.data.metrics)}
            for r in page
        ]  # fmt: skip
        token = page.token
        if not token:
            return out


class PolicyModel(mlflow.pyfunc.PythonModel):
    """Pyfunc wrapper of a d3rlpy policy saved as ``policy_dir/policy.d3``.

    ``policy_dir/policy.json`` holds ``{"features": [names...], "action_size": int}``.
    ``predict`` takes a DataFrame with (at least) those columns, in any order,
    and returns the greedy actions, shape (n,), int64.
    """

    def load_context(self, context: Any) -> None:
        import d3rlpy

        policy_dir = Path(context.artifacts["policy_dir"])
        spec = json.loads((policy_dir / "policy.json").read_text())
        self.features: list[str] = list(spec["features"])
        self.action_size = int(spec["action_size"])
        self.algo = d3rlpy.load_learnable(str(policy_dir / "policy.d3"), device=None)

    # A DataFrame type hint turns off MLflow's input validation (no signature is
    # logged), so extra columns and any column order reach predict unchanged.
    def predict(self, context: Any, model_input: pd.DataFrame, params: Any = None) -> np.ndarray:
        missing = [c for c in self.features if c not in model_input.columns]
        if missing:
            raise KeyError(
                f"policy input is missing feature columns {missing}; the policy needs "
                f"{self.features} (extra columns are ignored)"
            )
        x = model_input[self.features].to_numpy(dtype=np.float32)  # (n, n_features)
        return np.asarray(self.algo.predict(x), dtype=np.int64)  # (n,)


# mlflow.pyfunc warnings that do not apply: PolicyModel is ours and has no signature on purpose.
_PYFUNC_NOISE = ("Passing a Python object as `python_model`", "Failed to infer model signature")


def _not_noise(record: logging.LogRecord) -> bool:
    return not record.getMessage().startswith(_PYFUNC_NOISE)


@contextmanager
def _global_tracking_uri(tracking_uri: str) -> Iterator[None]:
    """Point MLflow's process-global tracking URI at ``tracking_uri``, under a lock.

    ``mlflow.set_tracking_uri`` also writes (or, for None, deletes) the
    ``MLFLOW_TRACKING_URI`` environment variable, so both are restored. The
    artifact-copy progress bar and two inapplicable pyfunc warnings are muted.
    """
    from mlflow.tracking._tracking_service import utils as tracking_utils

    pyfunc_logger = logging.getLogger("mlflow.pyfunc")
    env_keys = ("MLFLOW_TRACKING_URI", "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR")
    with _GLOBAL_URI_LOCK:
        old_uri = getattr(tracking_utils, "_tracking_uri", None)
        old_env = {k: os.environ.get(k) for k in env_keys}
        mlflow.set_tracking_uri(tracking_uri)
        os.environ["MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR"] = "false"
        pyfunc_logger.addFilter(_not_noise)
        try:
            yield
        finally:
            pyfunc_logger.removeFilter(_not_noise)
            mlflow.set_tracking_uri(old_uri)
            for key, value in old_env.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value


def register_policy(
    tracking_uri: str, run_id: str, model_dir: Path, model_name: str, alias: str = "champion"
) -> str:
    """Log ``model_dir`` (policy.d3 + policy.json) as a pyfunc model of ``run_id``,
    register it as a new version of ``model_name``, point ``alias`` at it, and
    return the version. Load it with ``mlflow.pyfunc.load_model(f"models:/{model_name}@{alias}")``.
    """
    import d3rlpy
    import torch

    model_dir = Path(model_dir)
    for needed in ("policy.d3", "policy.json"):
        if not (model_dir / needed).is_file():
            raise FileNotFoundError(f"register_policy: {model_dir / needed} does not exist")
    client = _client(tracking_uri)
    experiment_id = client.get_run(run_id).info.experiment_id
    # Made here so it lands in the run's experiment (Model.log would use the default one).
    logged = client.create_logged_model(experiment_id, name="policy", source_run_id=run_id)
    # The SQL registry store resolves a `models:/<model_id>` source with the
    # global MlflowClient(), so registration also runs under the global URI.
    with _global_tracking_uri(tracking_uri):
        info = mlflow.models.Model.log(
            artifact_path=None,  # required positionally; MLflow 3 uses `name`
            name="policy",
            flavor=mlflow.pyfunc,
            run_id=run_id,
            model_id=logged.model_id,
            python_model=PolicyModel(),
            artifacts={"policy_dir": str(model_dir)},
            pip_requirements=[  # explicit: inference is slow and warns
                f"d3rlpy=={d3rlpy.__version__}",
                f"torch=={torch.__version__.split('+')[0]}",
                f"numpy=={np.__version__}",
                f"pandas=={pd.__version__}",
                f"mlflow=={mlflow.__version__}",
            ],
        )
        try:
            client.create_registered_model(model_name)
        except MlflowException as e:
            if e.error_code not in _EXISTS:
                raise
        version = client.create_model_version(
            model_name, source=info.model_uri, run_id=run_id, model_id=logged.model_id
        ).version
    client.set_registered_model_alias(model_name, alias, str(version))
    return str(version)
