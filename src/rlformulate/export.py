"""``rlformulate export``: a logged table, as a study read it, written with its schema.

The source is a study directory (its ``result.json`` names the dataset and the config that read it)
or a stored table with a ``schema.json`` beside it (a collected dataset). The export is the table
after the checks and normalisation of ``dataset.source: file`` (steps from 0, terminal and
truncated columns, every other column kept), as ``dataset.parquet``, and its resolved column roles
as ``schema.json``. Labelled actions are written as their labels, with ``action_labels`` in the
schema, so ``dataset.source: file`` on the export (no ``dataset.schema`` needed) reads back the same
table, with the same fingerprint.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import DatasetConfig
from rlformulate.data import LoggedDataset, load_dataset
from rlformulate.records import write_json_atomic
from rlformulate.sources import open_dataset

FORMATS = ("parquet",)


def _from_study(result_path: Path) -> LoggedDataset:
    try:
        result = json.loads(result_path.read_text())
        cfg = DatasetConfig.model_validate(result["config"]["dataset"])
        path, fingerprint = Path(result["dataset"]["path"]), result["dataset"]["fingerprint"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{result_path}: not a study's result.json ({type(exc).__name__}: {exc})") from None
    data = open_dataset(cfg, path)
    if data.fingerprint != fingerprint:
        raise ConfigError(f"{result_path}: the dataset {path} has changed since the study read it (fingerprint "
                          f"{data.fingerprint}, the study's {fingerprint}); export the file itself, or rerun the study")
    return data


def dataset_to_export(target: str | Path) -> LoggedDataset:
    """The logged table of a study directory, its result.json, or a stored table (schema.json beside it).

    Raises ConfigError (DatasetError) naming the target and what it lacks.
    """
    target = Path(target)
    result = target / "result.json" if target.is_dir() else target if target.name == "result.json" else None
    if result is not None and result.is_file():
        return _from_study(result)
    table = target / "dataset.parquet" if target.is_dir() else target
    if table.is_file():
        return load_dataset(table)
    raise ConfigError(f"{target}: neither a study directory (with result.json) nor a dataset (a .parquet or .csv "
                      f"table with schema.json beside it, or a directory holding dataset.parquet)")


def export_parquet(data: LoggedDataset, out_dir: Path) -> Path:
    """Write ``out_dir/dataset.parquet`` and ``out_dir/schema.json``, each atomically; returns the table's path."""
    frame, schema = data.frame.copy(), data.schema
    if schema.action_labels is not None:  # the file's own labels, so reading the export maps them the same way
        frame[schema.action] = np.asarray(schema.action_labels, dtype=object)[frame[schema.action].to_numpy()]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".dataset.parquet.", suffix=".tmp")
    os.close(fd)
    try:
        frame.to_parquet(tmp, index=False)
        os.replace(tmp, out_dir / "dataset.parquet")
    finally:
        Path(tmp).unlink(missing_ok=True)
    write_json_atomic(schema.model_dump(mode="json"), out_dir / "schema.json")
    return out_dir / "dataset.parquet"
