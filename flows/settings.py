"""The embedded defaults (no server needed), read once at the edge: Prefect's, before Prefect is imported, and the MLflow store.

This module imports nothing of Prefect, so the CLI can call it before the first Prefect import.
"""

from __future__ import annotations

import os
from pathlib import Path


def tracking_uri(out: Path, given: str | None = None) -> str:
    """The MLflow store: ``given``, else ``$MLFLOW_TRACKING_URI``, else SQLite under the output directory."""
    return given or os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path(out) / 'mlflow.db'}"


def configure_prefect(out: Path) -> None:
    """Defaults for a run whose outputs go to ``out``; variables the user set are left alone."""
    os.environ.setdefault("PREFECT_HOME", str(out / ".prefect"))
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")
    os.environ.setdefault("PREFECT_RESULTS_PERSIST_BY_DEFAULT", "false")
    os.environ.setdefault("PREFECT_LOGGING_EXTRA_LOGGERS", "rlformulate")
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
