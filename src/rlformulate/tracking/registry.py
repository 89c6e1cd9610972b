"""The model registry: the winner's d3rlpy policy as an MLflow pyfunc model with an alias."""

from __future__ import annotations

import json
import logging
import os
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

import mlflow
import mlflow.pyfunc
import numpy as np
import pandas as pd
from mlflow.exceptions import MlflowException
from mlflow.protos.databricks_pb2 import (
    ALREADY_EXISTS,
    RESOURCE_ALREADY_EXISTS,
    ErrorCode,
)

from rlformulate.files import file_sha256
from rlformulate.tracking.runs import _client, retry_locked

_GLOBAL_URI_LOCK = threading.Lock()
_EXISTS = {ErrorCode.Name(RESOURCE_ALREADY_EXISTS), ErrorCode.Name(ALREADY_EXISTS)}


class PolicyFileChanged(ValueError):
    """A registered policy's ``policy.d3`` is not the file whose sha256 ``policy.json`` recorded at save."""


def check_policy_sha256(policy_dir: Path, recorded: str | None) -> None:
    """Refuse a ``policy.d3`` other than the one saved: it is a pickle, and unpickling runs code.

    ``save_policy`` records its sha256 in ``policy.json``; the ``study:`` and ``models:/`` references
    check it too (``rlformulate.policies.references``). Raises PolicyFileChanged.
    """
    d3 = Path(policy_dir) / "policy.d3"
    if not recorded:
        raise PolicyFileChanged(f"{policy_dir / 'policy.json'} records no sha256 of policy.d3 (saved by an older "
                                "version?); a policy file is a pickle, so it is loaded only when it is the file that "
                                "was saved: register the study's winner again")
    actual = file_sha256(d3)
    if actual != recorded:
        raise PolicyFileChanged(f"{d3} has {actual}, but {recorded} was recorded when it was saved; the file has "
                                "changed since, and a policy file is a pickle: it is not loaded")


def load_checked_policy(policy_dir: str | Path, device: str | None = "cpu:0") -> tuple[dict[str, Any], Any]:
    """``policy.json``'s spec and the d3rlpy algorithm ``save_policy`` wrote into ``policy_dir``, loaded
    only after ``check_policy_sha256`` (raises PolicyFileChanged)."""
    import d3rlpy

    policy_dir = Path(policy_dir)
    spec = json.loads((policy_dir / "policy.json").read_text())
    check_policy_sha256(policy_dir, spec.get("sha256"))  # before anything is unpickled
    return spec, d3rlpy.load_learnable(str(policy_dir / "policy.d3"), device=device)


class PolicyModel(mlflow.pyfunc.PythonModel):
    """Pyfunc wrapper of a d3rlpy policy saved as ``policy_dir/policy.d3``.

    ``policy_dir/policy.json`` holds ``{"features": [names...], "action_size": int}`` and, for a
    user's file with labelled actions, ``"action_labels": [label of action 0, 1, ...]``.
    ``predict`` takes a DataFrame with (at least) those columns, in any order, and returns the
    greedy actions, shape (n,): int64 indices, or the original labels (object) when there are labels.
    """

    def load_context(self, context: Any) -> None:
        spec, self.algo = load_checked_policy(context.artifacts["policy_dir"], device=None)
        self.features: list[str] = list(spec["features"])
        self.action_size = int(spec["action_size"])
        labels = spec.get("action_labels")
        self.action_labels = None if labels is None else np.asarray(labels, dtype=object)  # (action_size,)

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
        actions = np.asarray(self.algo.predict(x), dtype=np.int64)  # (n,)
        return actions if self.action_labels is None else self.action_labels[actions]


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
    tracking_uri: str, run_id: str, model_dir: Path, model_name: str, alias: str | Sequence[str] = "champion"
) -> str:
    """Log ``model_dir`` (policy.d3 + policy.json) as a pyfunc model of ``run_id``,
    register it as a new version of ``model_name``, point ``alias`` (one or several) at it, and
    return the version. Load it with ``mlflow.pyfunc.load_model(f"models:/{model_name}@{alias}")``.
    """
    import d3rlpy
    import torch

    model_dir = Path(model_dir)
    for needed in ("policy.d3", "policy.json"):
        if not (model_dir / needed).is_file():
            raise FileNotFoundError(f"register_policy: {model_dir / needed} does not exist")
    check_policy_sha256(model_dir, json.loads((model_dir / "policy.json").read_text()).get("sha256"))
    client = _client(tracking_uri)
    experiment_id = client.get_run(run_id).info.experiment_id
    # Made here so it lands in the run's experiment (Model.log would use the default one).
    logged = client.create_logged_model(experiment_id, name="policy", source_run_id=run_id)
    # The SQL registry store resolves a `models:/<model_id>` source with the
    # global MlflowClient(), so registration also runs under the global URI.
    with _global_tracking_uri(tracking_uri):
        # the fluent log is not one of _RetryingClient's calls: retried here while SQLite is locked
        info = retry_locked(
            mlflow.models.Model.log,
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
    for name in [alias] if isinstance(alias, str) else alias:
        client.set_registered_model_alias(model_name, name, str(version))
    return str(version)


def drop_alias(tracking_uri: str, model_name: str, alias: str) -> bool:
    """Remove ``model_name@alias`` if the registry has it; returns whether it did."""
    client = _client(tracking_uri)
    try:
        client.get_model_version_by_alias(model_name, alias)
    except MlflowException:
        return False
    client.delete_registered_model_alias(model_name, alias)
    return True
