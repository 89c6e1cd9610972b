"""Record files on disk: JSON written atomically, and the execution record ``<study_dir>/run.json``.

``run.json`` records the execution in progress (parent run id, tracking URI, config, status);
``rlformulate.session`` resumes an execution from it. A leaf module: it imports nothing of ours.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

RECORD = "run.json"


def contained(root: Path, *parts: str) -> Path:
    """``root / parts...`` (as given), once its resolved form is checked to lie inside ``root``. Raises ValueError.

    Every name a config gives (study, candidate, reward, policy) already has a pattern; this is the
    check on the path itself, against ``..``, absolute parts and symbolic links that lead out.
    """
    base = Path(root).resolve()
    path = base.joinpath(*parts).resolve()
    if path != base and base not in path.parents:
        raise ValueError(f"{Path(root).joinpath(*parts)}: resolves to {path}, outside {base}")
    return Path(root).joinpath(*parts)


def write_json_atomic(obj: dict, path: Path) -> Path:
    """Write JSON so that readers never see a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(obj, fh, indent=2)
    os.replace(tmp, path)
    return path


def load_record(study_dir: Path) -> dict | None:
    path = Path(study_dir) / RECORD
    return json.loads(path.read_text()) if path.is_file() else None


def update_record(study_dir: Path, **fields) -> dict:
    record = {**(load_record(study_dir) or {}), **fields, "updated": time.time()}
    write_json_atomic(record, Path(study_dir) / RECORD)
    return record
