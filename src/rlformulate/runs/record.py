"""The execution record ``<study_dir>/run.json``: parent run id, tracking URI, config, status.

Each execution keeps its own ``executions/<parent run id>/run.json``; ``run.json`` beside them is
a copy of the latest. ``rlformulate.runs.execution`` resumes an execution from it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from rlformulate.files import contained, write_json_atomic

RECORD = "run.json"
EXECUTIONS = "executions"


def execution_dir(study_dir: Path, parent_run_id: str) -> Path:
    """``<study_dir>/executions/<parent run id>``: one execution's own ``run.json`` and ``result.json``."""
    return contained(study_dir, EXECUTIONS, parent_run_id)


def load_record(study_dir: Path, parent_run_id: str | None = None) -> dict | None:
    """The latest execution's record (``<study_dir>/run.json``), or the record of execution ``parent_run_id``."""
    path = (execution_dir(study_dir, parent_run_id) if parent_run_id else Path(study_dir)) / RECORD
    return json.loads(path.read_text()) if path.is_file() else None


def update_record(study_dir: Path, **fields) -> dict:
    """Update one execution's record, and point ``<study_dir>/run.json`` at it as the latest.

    The execution is ``fields["parent_run_id"]``, else the one ``run.json`` names. Each execution
    merges into its own ``executions/<id>/run.json``, so two executions of the same study at once
    never mix their fields; ``run.json`` is a whole copy of the last one updated, with
    ``"execution": "executions/<id>"``.
    """
    parent = fields.get("parent_run_id") or (load_record(study_dir) or {}).get("parent_run_id")
    own = (load_record(study_dir, parent) if parent else None) or (load_record(study_dir) if not parent else None)
    record = {**(own or {}), **fields, "updated": time.time()}
    if parent:
        record["execution"] = f"{EXECUTIONS}/{parent}"
        write_json_atomic(record, execution_dir(study_dir, parent) / RECORD)
    write_json_atomic(record, Path(study_dir) / RECORD)
    return record
