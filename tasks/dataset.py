"""The logged table as a Prefect task, shared by every study kind: collected once per collect config."""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

from prefect import task

from rlformulate.config.sections import DatasetConfig
from rlformulate.data import sources
from rlformulate.tasks.results import DatasetFile


def _collect_cache_key(context, parameters) -> str | None:
    """Cached by collect config; a deleted or rewritten table is collected again."""
    cfg: DatasetConfig = parameters["dataset"]
    path = sources.dataset_path(cfg, Path(parameters["cache_root"]))
    if not path.is_file():
        return None
    # a key is a file name in Prefect's result storage: a user's table is named by a digest of its path
    name = sources.collect_key(cfg) if cfg.source not in ("file", "minari") else f"file-{hashlib.sha256(str(path).encode()).hexdigest()[:16]}"
    # "-file": results persisted before this task returned a DatasetFile are bare paths, never read back as one
    return f"{name}-{path.stat().st_mtime_ns}-file"


@task(name="collect-dataset", cache_key_fn=_collect_cache_key, persist_result=True)
def collect_dataset(dataset: DatasetConfig, cache_root: str, show_progress: bool = True) -> DatasetFile:
    logging.getLogger("rlformulate").setLevel(logging.INFO)
    return DatasetFile(str(sources.ensure_dataset(dataset, Path(cache_root), show_progress)))
