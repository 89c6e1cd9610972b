"""Workers that share no disk with the flow: the logged table by content, their own directory, policies brought back.

The flow publishes the table once per fingerprint as MLflow artifacts: one run of the experiment
``rlformulate-datasets``, tagged ``rlformulate.dataset.fingerprint``, holding the table file (and
its ``schema.json``). A worker opens the table at the flow's path when it sees that path, and
otherwise downloads it through the tracking server into its cache,
``$RLFORMULATE_CACHE_DIR/datasets/<fingerprint>/`` (default ``~/.cache/rlformulate``), once.
A fetched table must have the published fingerprint.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from pathlib import Path

from rlformulate import tracking
from rlformulate.config.sections import DatasetConfig
from rlformulate.data import DatasetError, LoggedDataset
from rlformulate.sources import open_dataset

EXPERIMENT = "rlformulate-datasets"
FINGERPRINT_TAG = "rlformulate.dataset.fingerprint"
ARTIFACT_PATH = "dataset"
LOG = logging.getLogger("rlformulate")


def cache_root() -> Path:
    """This machine's cache: ``$RLFORMULATE_CACHE_DIR``, else ``$XDG_CACHE_HOME/rlformulate``, else ``~/.cache/rlformulate``."""
    given = os.environ.get("RLFORMULATE_CACHE_DIR")
    if given:
        return Path(given)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rlformulate"


def publish_dataset(dataset: LoggedDataset, tracking_uri: str, artifact_root: str | None) -> dict:
    """Log the table once per fingerprint; returns the handle workers fetch it by.

    ``{"fingerprint", "run_id", "file", "tracking_uri"}``: plain strings, safe to pass to tasks.
    """
    exp = tracking.get_or_create_experiment(tracking_uri, EXPERIMENT, artifact_root)
    location = tracking.artifact_location(tracking_uri, exp)
    if tracking_uri.startswith(("http:", "https:")) and location.startswith(("/", "file:")):
        LOG.warning("the MLflow server at %s keeps artifacts at %s, a path on its own disk: workers on other "
                    "machines cannot write or read them; start it with --serve-artifacts", tracking_uri, location)
    tags = {FINGERPRINT_TAG: dataset.fingerprint}
    found = tracking.runs_tagged(tracking_uri, exp, tags, status="FINISHED")
    if found:
        run_id = found[0]
    else:
        run_id = tracking.start_run(tracking_uri, exp, run_name=dataset.name, tags={**tags, "rlformulate.dataset": dataset.name})
        try:
            tracking.log_artifact(tracking_uri, run_id, dataset.path, ARTIFACT_PATH)
            if dataset.path.with_name("schema.json").is_file():
                tracking.log_artifact(tracking_uri, run_id, dataset.path.with_name("schema.json"), ARTIFACT_PATH)
        except BaseException:
            tracking.end_run(tracking_uri, run_id, "FAILED")  # never found by the next publish
            raise
        tracking.end_run(tracking_uri, run_id, "FINISHED")
    return {"fingerprint": dataset.fingerprint, "run_id": run_id, "file": dataset.path.name,
            "tracking_uri": tracking_uri}


def cached_path(published: dict, root: Path | None = None) -> Path:
    """Where this machine keeps the published table."""
    return (root or cache_root()) / "datasets" / published["fingerprint"].split(":", 1)[-1][:32] / published["file"]


def fetch_dataset(published: dict, root: Path | None = None) -> Path:
    """The published table on this machine: from the cache, else downloaded into it (atomically)."""
    path = cached_path(published, root)
    if path.is_file():
        return path
    path.parent.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".fetch-", dir=path.parent.parent))
    try:
        tracking.download_artifacts(published["tracking_uri"], published["run_id"], staging, ARTIFACT_PATH)
        try:
            os.replace(staging / ARTIFACT_PATH, path.parent)
        except OSError:  # another task on this machine fetched it first
            if not path.is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return path


def open_worker_dataset(cfg: DatasetConfig, path: str, published: dict | None) -> LoggedDataset:
    """The table a task reads: at the flow's ``path`` if this machine sees it, else fetched by content."""
    if Path(path).is_file() or not published:
        return open_dataset(cfg, Path(path))
    dataset = open_dataset(cfg, fetch_dataset(published))
    if dataset.fingerprint != published["fingerprint"]:
        raise DatasetError(f"the fetched dataset {dataset.path} has fingerprint {dataset.fingerprint}, not the "
                           f"published {published['fingerprint']}: delete {dataset.path.parent} and run again")
    return dataset


def worker_dir(study_dir: str) -> Path:
    """Where a task writes its files (policies): the flow's study directory if this machine sees it (the flow has
    written its ``run.json`` there), else ``<cache>/work/<study>`` (the files also go to MLflow)."""
    study = Path(study_dir)
    return study if (study / "run.json").is_file() else cache_root() / "work" / study.name


def localize_policy(entry: dict, study_dir: Path, tracking_uri: str) -> dict:
    """A finished entry whose ``policy_dir`` a worker wrote outside ``study_dir`` (it did not see the flow's disk):
    its run's ``policy`` artifact, downloaded into ``<study_dir>/policies/<same name>``, so that ``result.json``
    names a directory on the flow's disk."""
    remote = entry.get("policy_dir")
    if entry.get("status") != "finished" or not remote or not entry.get("mlflow_run_id"):
        return entry
    if (Path(remote) / "policy.d3").is_file() and Path(remote).resolve().is_relative_to(Path(study_dir).resolve()):
        return entry
    local = Path(study_dir) / "policies" / Path(remote).name
    if not (local / "policy.d3").is_file():
        local.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=local.parent) as tmp:
            tracking.download_artifacts(tracking_uri, entry["mlflow_run_id"], Path(tmp), "policy")
            shutil.rmtree(local, ignore_errors=True)
            os.replace(Path(tmp) / "policy", local)
    return {**entry, "policy_dir": str(local)}
