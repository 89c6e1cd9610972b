"""Where the logged table comes from: a built-in collector (cached by config and collecting code) or the user's file."""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import os
from pathlib import Path

from rlformulate.config.sections import DatasetConfig
from rlformulate.data.minari_source import read_minari
from rlformulate.data.table import LoggedDataset, load_dataset, read_schema
from rlformulate.data.user_files import read_user_file
from rlformulate.fingerprint import tree_fingerprint

COLLECTOR_VERSION = "1"  # bump when the collector's output for a given config changes
COLLECTOR_SOURCES = ("collect", "envs", "fast")  # what a collected table depends on: collectors, simulators, DDQN


@functools.cache
def collector_fingerprint() -> str:
    """A fingerprint of the source the collected tables come from (``COLLECTOR_SOURCES``), once per process.

    A change to a simulator or a collector (a recalibrated MATB-II operator, say) gives new dataset
    keys, so a table collected by the old code is not reused as if it were current. A change
    elsewhere (an estimator) keeps the tables: they take long to collect and do not depend on it.
    """
    root = Path(__file__).resolve().parent
    return hashlib.sha256("".join(tree_fingerprint(root / d) for d in COLLECTOR_SOURCES).encode()).hexdigest()[:16]


def collect_key(cfg: DatasetConfig) -> str:
    """Stable id of a collect config and the collecting code: same config and code, same stored dataset."""
    payload = json.dumps(
        {"source": cfg.source, "collect": cfg.collect.model_dump(mode="json"), "v": COLLECTOR_VERSION,
         "code": collector_fingerprint()},
        sort_keys=True,
    )
    return f"{cfg.source}-{hashlib.sha256(payload.encode()).hexdigest()[:16]}"


def dataset_path(cfg: DatasetConfig, cache_root: Path) -> Path:
    """Path of the table this config reads (collected tables live under ``cache_root``)."""
    if cfg.source == "file" or (cfg.source == "minari" and Path(cfg.path).is_dir()):
        return Path(cfg.path).resolve()
    if cfg.source == "minari":
        return Path(cfg.path)  # a local dataset id, looked up by minari
    return (cache_root / collect_key(cfg) / "dataset.parquet").resolve()


def ensure_dataset(cfg: DatasetConfig, cache_root: Path, show_progress: bool = True) -> Path:
    """Collect the dataset unless a stored one with the same collect config exists."""
    path = dataset_path(cfg, cache_root)
    if cfg.source in ("file", "minari") or path.is_file():
        return path
    with _collect_lock(path.parent):  # studies started at once collect it once; the others wait and reuse it
        if path.is_file():
            return path
        if cfg.source == "lunarlander":
            from rlformulate.collect import collect_lunarlander

            collect_lunarlander(cfg.collect, path.parent, show_progress=show_progress)
            return path
        if cfg.source == "matb":
            from rlformulate.collect.matb import collect_matb

            return collect_matb(cfg.collect, path.parent, show_progress=show_progress)
    raise ValueError(f"unknown dataset source {cfg.source!r}")


@contextlib.contextmanager
def _collect_lock(out_dir: Path):
    """An exclusive ``flock`` on the directory that holds the datasets, for one collection.

    The directory itself is locked, so no lock file joins the stored datasets; collections of
    different datasets started at once run one after the other.
    """
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(out_dir.parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def open_dataset(cfg: DatasetConfig, path: Path) -> LoggedDataset:
    """The logged table of ``cfg`` at ``path``: a collected table as stored, a user's file checked and normalised."""
    if cfg.source == "minari":
        return read_minari(path)
    if cfg.source != "file":
        return load_dataset(path)
    schema = cfg.table_schema or read_schema(Path(path))
    return read_user_file(path, schema, on_invalid=cfg.on_invalid, max_actions=cfg.max_actions)
