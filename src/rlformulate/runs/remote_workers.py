"""Workers that share no disk with the flow: the logged table by content, their own directory, policies brought back.

The flow publishes the table once per fingerprint as MLflow artifacts: one run of the experiment
``rlformulate-datasets``, tagged ``rlformulate.dataset.fingerprint``, holding the table file (and
its ``schema.json``). A worker opens the table at the flow's path when it sees that path, and
otherwise downloads it through the tracking server into its cache,
``$RLFORMULATE_CACHE_DIR/datasets/<fingerprint>/`` (default ``~/.cache/rlformulate``), once.
A fetched table must have the published fingerprint.

Other files the flow prepares for every task (the reward study's pi+ and pi-, the OPE-quality
study's behaviour probabilities) travel the same way, one run per sha256 of the file (tag
``rlformulate.file.sha256``), fetched into ``<cache>/files/<sha256>/`` and checked.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from pathlib import Path

from rlformulate import tracking
from rlformulate.config.sections import DatasetConfig
from rlformulate.data.sources import open_dataset
from rlformulate.data.table import DatasetError, LoggedDataset
from rlformulate.files import file_sha256

EXPERIMENT = "rlformulate-datasets"
FINGERPRINT_TAG = "rlformulate.dataset.fingerprint"
FILE_TAG = "rlformulate.file.sha256"
ARTIFACT_PATH = "dataset"
FILE_ARTIFACT_PATH = "file"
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
    files = [dataset.path] + [p for p in [dataset.path.with_name("schema.json")] if p.is_file()]
    run_id = _published_run(tracking_uri, artifact_root, {FINGERPRINT_TAG: dataset.fingerprint},
                            {"rlformulate.dataset": dataset.name}, dataset.name, files, ARTIFACT_PATH)
    return {"fingerprint": dataset.fingerprint, "run_id": run_id, "file": dataset.path.name,
            "tracking_uri": tracking_uri}


def publish_files(paths, tracking_uri: str, artifact_root: str | None) -> dict[str, dict]:
    """Log each file once per sha256; returns ``{flow path: {"sha256", "run_id", "file", "tracking_uri"}}``."""
    out = {}
    for path in map(Path, paths):
        sha = file_sha256(path)
        run_id = _published_run(tracking_uri, artifact_root, {FILE_TAG: sha}, {"rlformulate.file": path.name},
                                path.name, [path], FILE_ARTIFACT_PATH)
        out[str(path)] = {"sha256": sha, "run_id": run_id, "file": path.name, "tracking_uri": tracking_uri}
    return out


def _published_run(tracking_uri: str, artifact_root: str | None, key: dict, tags: dict, name: str, files: list[Path],
                   artifact_path: str) -> str:
    """The finished run of ``rlformulate-datasets`` tagged ``key``, else a new one holding ``files``."""
    exp = tracking.get_or_create_experiment(tracking_uri, EXPERIMENT, artifact_root)
    location = tracking.artifact_location(tracking_uri, exp)
    if tracking_uri.startswith(("http:", "https:")) and location.startswith(("/", "file:")):
        LOG.warning("the MLflow server at %s keeps artifacts at %s, a path on its own disk: workers on other "
                    "machines cannot write or read them; start it with --serve-artifacts", tracking_uri, location)
    found = tracking.runs_tagged(tracking_uri, exp, key, status="FINISHED")
    if found:
        return found[0]
    run_id = tracking.start_run(tracking_uri, exp, run_name=name, tags={**key, **tags})
    try:
        for path in files:
            tracking.log_artifact(tracking_uri, run_id, path, artifact_path)
    except BaseException:
        tracking.end_run(tracking_uri, run_id, "FAILED")  # never found by the next publish
        raise
    tracking.end_run(tracking_uri, run_id, "FINISHED")
    return run_id


def cached_path(published: dict, root: Path | None = None) -> Path:
    """Where this machine keeps the published table."""
    return (root or cache_root()) / "datasets" / published["fingerprint"].split(":", 1)[-1][:32] / published["file"]


def fetch_dataset(published: dict, root: Path | None = None) -> Path:
    """The published table on this machine: from the cache, else downloaded into it (atomically)."""
    return _fetch(published, cached_path(published, root), ARTIFACT_PATH)


def _fetch(published: dict, path: Path, artifact_path: str) -> Path:
    """``published``'s artifacts in ``path.parent`` (``path`` is one of them), downloaded once, atomically."""
    if path.is_file():
        return path
    path.parent.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".fetch-", dir=path.parent.parent))
    try:
        tracking.download_artifacts(published["tracking_uri"], published["run_id"], staging, artifact_path)
        try:
            os.replace(staging / artifact_path, path.parent)
        except OSError:  # another task on this machine fetched it first
            if not path.is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return path


def worker_file(path: str, published: dict | None, root: Path | None = None) -> str:
    """A file the flow prepared, on this machine: at the flow's ``path`` if this machine sees it, else the published
    copy, fetched into ``<cache>/files/`` and checked against its sha256. Raises DatasetError on a mismatch."""
    if Path(path).is_file() or not published:
        return path
    local = _fetch(published, (root or cache_root()) / "files" / published["sha256"].split(":", 1)[-1][:32]
                   / published["file"], FILE_ARTIFACT_PATH)
    if file_sha256(local) != published["sha256"]:
        raise DatasetError(f"the fetched file {local} has {file_sha256(local)}, not the published {published['sha256']}: "
                           f"delete {local.parent} and run again")
    return str(local)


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
