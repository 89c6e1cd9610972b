"""MLflow runs with explicit tracking URIs and run ids (the fluent active run is thread-local)."""

from __future__ import annotations

import fcntl
import functools
import json
import logging
import os
import random
import threading
import time
import warnings
from pathlib import Path
from typing import Any, Mapping

import mlflow
import mlflow.data
import mlflow.pyfunc
import numpy as np
from mlflow.entities import DatasetInput, InputTag, Metric, Param, RunTag
from mlflow.exceptions import MlflowException
from mlflow.protos.databricks_pb2 import (
    ALREADY_EXISTS,
    RESOURCE_ALREADY_EXISTS,
    RESOURCE_DOES_NOT_EXIST,
    ErrorCode,
)
from mlflow.utils.mlflow_tags import MLFLOW_DATASET_CONTEXT

MAX_PARAM_VALUE_LENGTH = 6000  # mlflow.utils.validation.MAX_PARAM_VAL_LENGTH
MAX_DIGEST_LENGTH = 36  # the width of MLflow's datasets.digest column
# MLflow 3's UI opens an experiment in this mode by this tag; without it, in the GenAI (traces) mode
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}
_BATCH_LIMITS = {"metrics": 1000, "params": 100, "tags": 100}  # per log_batch request
_SCALARS = (str, bool, int, float, np.generic, type(None))
_RUN_END_STATUSES = ("FINISHED", "FAILED", "KILLED")
PARENT_RUN_TAG = "mlflow.parentRunId"

# mlflow.models.Model.log resolves the process-global tracking URI; serialise it.
_GLOBAL_URI_LOCK = threading.Lock()
_EXISTS = {ErrorCode.Name(RESOURCE_ALREADY_EXISTS), ErrorCode.Name(ALREADY_EXISTS)}


LOG = logging.getLogger("rlformulate")
LOCKED_RETRIES = 8  # with LOCKED_BASE_DELAY_S doubling (capped at 4 s) and jitter: about 25 s at most
LOCKED_BASE_DELAY_S = 0.1
_LOCKED = ("database is locked", "database table is locked", "sqlite_busy")


def is_locked(exc: BaseException) -> bool:
    """A SQLite store busy with another writer: ``database is locked``, however MLflow/SQLAlchemy wrapped it."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if any(s in str(exc).lower() for s in _LOCKED):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def retry_locked(fn, *args, retries: int = LOCKED_RETRIES, base_delay: float = LOCKED_BASE_DELAY_S, **kwargs):
    """``fn(*args, **kwargs)``, retried with exponential backoff (and jitter) while the store is locked.

    SQLite waits out a busy store for its busy timeout, but it returns "database is locked" at once
    when two writers would deadlock, and many worker processes writing per-epoch metrics meet that.
    A locked write was rolled back, so trying it again is safe. Other errors are raised at once.
    """
    for attempt in range(retries + 1):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            if attempt == retries or not is_locked(exc):
                raise
            delay = min(4.0, base_delay * 2 ** attempt) * (0.5 + random.random())
            LOG.debug("tracking store locked (%s); retry %d in %.2f s", type(exc).__name__, attempt + 1, delay)
            time.sleep(delay)


class _RetryingClient:
    """An ``MlflowClient`` whose calls are retried while a SQLite store is locked (``retry_locked``)."""

    def __init__(self, client: mlflow.MlflowClient):
        self._inner = client

    def __getattr__(self, name: str):
        attr = getattr(self._inner, name)
        if not callable(attr) or name.startswith("_"):
            return attr
        return functools.partial(retry_locked, attr)


_READY: set[str] = set()  # SQLite stores this process has seen created
_READY_LOCK = threading.Lock()


def _ensure_sqlite_store(tracking_uri: str) -> None:
    """Create a new SQLite store under an exclusive lock on its directory, once per process.

    MLflow creates a store's tables by running its migrations on first use; two processes doing
    that at once on a new file fail ("duplicate column name"). The first one creates it, the
    others wait and find it made.
    """
    if not tracking_uri.startswith("sqlite:///") or tracking_uri in _READY:
        return
    path = Path(tracking_uri.removeprefix("sqlite:///").split("?")[0])
    with _READY_LOCK:
        if tracking_uri in _READY:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            retry_locked(mlflow.MlflowClient(tracking_uri=tracking_uri).search_experiments, max_results=1)
        finally:
            os.close(fd)  # releases the lock
        _READY.add(tracking_uri)


def _client(tracking_uri: str) -> mlflow.MlflowClient:
    _ensure_sqlite_store(tracking_uri)
    return _RetryingClient(mlflow.MlflowClient(tracking_uri=tracking_uri, registry_uri=tracking_uri))


def run_exists(tracking_uri: str, run_id: str) -> bool:
    """Whether the store has the run. Only "not found" is False: any other error (a locked store) is raised."""
    try:
        _client(tracking_uri).get_run(run_id)
    except MlflowException as exc:
        if exc.error_code == ErrorCode.Name(RESOURCE_DOES_NOT_EXIST):
            return False
        raise
    return True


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



def get_or_create_experiment(
    tracking_uri: str, name: str, artifact_location: str | None = None
) -> str:
    """Id of the experiment ``name``, created (with ``artifact_location``) if new."""
    client = _client(tracking_uri)
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        try:
            return client.create_experiment(name, artifact_location=artifact_location, tags=EXPERIMENT_KIND)
        except MlflowException as e:  # another worker created it first
            if e.error_code not in _EXISTS:
                raise
            experiment = client.get_experiment_by_name(name)
            assert experiment is not None
    if "mlflow.experimentKind" not in experiment.tags:  # made by an earlier version, or by hand
        for key, value in EXPERIMENT_KIND.items():
            client.set_experiment_tag(experiment.experiment_id, key, value)
    if experiment.lifecycle_stage == "deleted":
        raise ValueError(
            f"MLflow experiment {name!r} (id {experiment.experiment_id}) at {tracking_uri} is "
            "deleted. Restore it in the MLflow UI, or purge it with `mlflow gc`, then run again."
        )
    return experiment.experiment_id


PROVENANCE_PACKAGES = ("torch", "d3rlpy", "prefect", "mlflow", "gymnasium", "numpy", "pandas", "scikit-learn")


@functools.cache
def provenance_tags() -> dict[str, str]:
    """What produced a run: rlformulate's version and source fingerprint, Python's and each package's version.

    ``rlformulate.source`` is the fingerprint of the package's own source that every cache key
    holds (``rlformulate.fingerprint.source_fingerprint``); ``rlformulate.versions.<package>`` are the
    installed distributions' versions (read from their metadata, nothing is imported).
    """
    import platform
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    from rlformulate.fingerprint import source_fingerprint
    from rlformulate.version import __version__

    tags = {"rlformulate.version": __version__, "rlformulate.source": source_fingerprint(),
            "rlformulate.versions.python": platform.python_version()}
    for name in PROVENANCE_PACKAGES:
        try:
            tags[f"rlformulate.versions.{name}"] = installed(name)
        except PackageNotFoundError:
            tags[f"rlformulate.versions.{name}"] = "not installed"
    return tags


def start_run(
    tracking_uri: str,
    experiment_id: str,
    run_name: str,
    tags: Mapping[str, Any],
    parent_run_id: str | None = None,
) -> str:
    """Create a RUNNING run and return its id; ``parent_run_id`` makes it a child run.

    Every run gets the provenance tags (``provenance_tags``: versions and source fingerprint)
    besides ``tags``.
    """
    all_tags = {**provenance_tags(), **{k: str(v) for k, v in tags.items()}}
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
    """Log ``metrics`` at ``step``; a None (an undefined value) is left out, NaN is kept (MLflow stores it)."""
    ts = int(time.time() * 1000)
    entities = [Metric(k, float(v), ts, int(step)) for k, v in metrics.items() if v is not None]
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


def artifact_location(tracking_uri: str, experiment_id: str) -> str:
    """Where the experiment's artifacts go (``mlflow-artifacts:/...`` when the server proxies them)."""
    return _client(tracking_uri).get_experiment(experiment_id).artifact_location


def runs_tagged(tracking_uri: str, experiment_id: str, tags: Mapping[str, str], status: str | None = None) -> list[str]:
    """Ids of the runs of ``experiment_id`` carrying all of ``tags`` (and in ``status``, if given), oldest first."""
    query = " and ".join(f"tags.`{k}` = '{v}'" for k, v in tags.items())
    if status is not None:
        query += f" and attributes.status = '{status}'"
    runs = _client(tracking_uri).search_runs([experiment_id], query, order_by=["attributes.start_time ASC"])
    return [r.info.run_id for r in runs]


def get_run_info(tracking_uri: str, run_id: str) -> dict[str, Any]:
    """``{run_id, experiment_id, status, tags, params, metrics}`` of one run."""
    run = _client(tracking_uri).get_run(run_id)
    return {"run_id": run.info.run_id, "experiment_id": run.info.experiment_id, "status": run.info.status,
            "tags": dict(run.data.tags), "params": dict(run.data.params), "metrics": dict(run.data.metrics)}


def reopen_run(tracking_uri: str, run_id: str) -> None:
    """Mark a run RUNNING again (a rerun attaching to its parent run)."""
    _client(tracking_uri).update_run(run_id, status="RUNNING")


def copy_run(
    tracking_uri: str, source_run_id: str, experiment_id: str, parent_run_id: str, run_name: str,
    tags: Mapping[str, Any],
) -> str:
    """A FINISHED child of ``parent_run_id`` with the source run's params, tags and metric histories."""
    client = _client(tracking_uri)
    source = client.get_run(source_run_id)
    keep = {k: v for k, v in source.data.tags.items() if not k.startswith("mlflow.")}
    run_id = start_run(tracking_uri, experiment_id, run_name, {**keep, **tags}, parent_run_id=parent_run_id)
    _log_batch(client, run_id, "params", [Param(k, v) for k, v in source.data.params.items()])
    metrics = []
    for key in source.data.metrics:
        metrics += [Metric(m.key, m.value, m.timestamp, m.step) for m in client.get_metric_history(source_run_id, key)]
    _log_batch(client, run_id, "metrics", metrics)
    if source.inputs and source.inputs.dataset_inputs:
        client.log_inputs(run_id, datasets=list(source.inputs.dataset_inputs))
    end_run(tracking_uri, run_id, "FINISHED")
    return run_id


def log_dataset(tracking_uri: str, run_id: str, frame, source: str, name: str, fingerprint: str) -> None:
    """The logged table as the run's MLflow dataset input (context ``training``), digest from its fingerprint.

    MLflow's digest holds 36 characters: the first 36 hex digits of the content fingerprint.
    """
    digest = fingerprint.split(":", 1)[-1][:MAX_DIGEST_LENGTH]
    with warnings.catch_warnings():  # MLflow's hints on schema inference and local sources, once per run
        warnings.simplefilter("ignore", UserWarning)
        dataset = mlflow.data.from_pandas(frame, source=source, name=name, digest=digest)
        entity = DatasetInput(dataset._to_mlflow_entity(), tags=[InputTag(MLFLOW_DATASET_CONTEXT, "training")])
    _client(tracking_uri).log_inputs(run_id, datasets=[entity])


def metric_histories(tracking_uri: str, run_id: str, keys: list[str]) -> dict[str, list[tuple[int, float]]]:
    """``{key: [(step, value), ...]}`` of a run's metrics (absent keys left out), by step."""
    client, out = _client(tracking_uri), {}
    for key in keys:
        history = sorted((m.step, m.value) for m in client.get_metric_history(run_id, key))
        if history:
            out[key] = history
    return out


def download_artifacts(tracking_uri: str, run_id: str, dst: Path, path: str = "") -> Path:
    """Download a run's artifacts (all of them, or ``path``) into ``dst``."""
    return Path(_client(tracking_uri).download_artifacts(run_id, path, str(dst)))


def load_dict(tracking_uri: str, run_id: str, artifact_file: str) -> Any:
    """A JSON artifact of a run (e.g. the parent run's ``config.json``)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = _client(tracking_uri).download_artifacts(run_id, artifact_file, tmp)
        return json.loads(Path(path).read_text())
