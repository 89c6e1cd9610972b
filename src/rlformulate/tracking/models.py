"""Fetch a registered policy (``register_policy``) back from the MLflow model registry."""

from __future__ import annotations

import os
import re
from pathlib import Path

import mlflow.artifacts
import yaml
from mlflow.exceptions import MlflowException

from rlformulate.tracking.runs import _client


def download_policy(tracking_uri: str, model_uri: str, dst: Path) -> Path:
    """Download ``models:/<name>@<alias>`` (or ``models:/<name>/<version>``) into ``dst``.

    Returns the local ``policy_dir`` (``policy.d3`` + ``policy.json``) of the pyfunc model that
    ``register_policy`` logged. Raises LookupError when the model, alias or version is unknown.
    """
    m = re.match(r"^models:/([^@/]+)(?:@([^@/]+)|/(\d+))$", model_uri)
    if not m:
        raise LookupError(f"{model_uri!r} is not models:/<name>@<alias> or models:/<name>/<version>")
    name, alias, version = m.groups()
    client = _client(tracking_uri)
    try:
        mv = client.get_model_version_by_alias(name, alias) if alias else client.get_model_version(name, version)
        uri = client.get_model_version_download_uri(name, mv.version)
    except MlflowException as exc:
        raise LookupError(f"not in the model registry at {tracking_uri} ({exc.error_code})") from None
    dst = Path(dst) / f"{name}-v{mv.version}"
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
    local = Path(mlflow.artifacts.download_artifacts(artifact_uri=uri, dst_path=str(dst)))
    flavor = yaml.safe_load((local / "MLmodel").read_text())["flavors"]["python_function"]
    artifact = (flavor.get("artifacts") or {}).get("policy_dir")
    if not artifact:
        raise LookupError(f"model {name} version {mv.version} is not an rlformulate policy (no policy_dir artifact)")
    return local / artifact["path"]
