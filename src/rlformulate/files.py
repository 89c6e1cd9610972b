"""Files on disk, written safely: atomically, inside their root, identified by their hash.

``write_atomic`` is the one way a file is written: a temporary file beside the target, fsync,
``os.replace``, the temporary file removed on any error, mode 0644. ``replace_dir`` puts a
directory written beside its target in place as one unit. ``contained`` checks that a path a
config names stays inside its root, and ``file_sha256`` is how a file is identified. A leaf
module: it imports nothing of ours.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO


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


FILE_MODE = 0o644


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every filesystem lets a directory be opened
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_atomic(path: Path, content: bytes | str | Callable[[IO[bytes]], object]) -> Path:
    """Write ``path`` so that readers see the old file or the whole new one, never a part.

    ``content`` is bytes, text (UTF-8) or a function that writes to a binary file object. The
    temporary file (``.<name>.*.tmp`` beside the target) is fsynced, given mode 0644 and renamed
    over the target; on any error it is removed and the target is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(content):
                content(fh)
            else:
                fh.write(content.encode() if isinstance(content, str) else content)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)
    return path


def json_safe(obj):
    """``obj`` with every non-finite float (NaN, +-inf; numpy's too) replaced by None, numpy scalars made Python's.

    JSON has no NaN or infinity: ``json.dumps`` writes ``NaN``, which strict readers (``jq``, browsers,
    other languages) refuse. An undefined number (Cohen's d of two constant samples, the utilization
    of an agent that uses no feature) is ``null`` in every record we write.
    """
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and hasattr(obj, "dtype") and getattr(obj, "shape", None) == ():
        obj = obj.item()  # a numpy scalar
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json_atomic(obj: dict, path: Path) -> Path:
    """JSON through ``write_atomic``; non-finite numbers become null (``json_safe``), never ``NaN``."""
    return write_atomic(path, json.dumps(json_safe(obj), indent=2, allow_nan=False))


def staging_dir(target: Path) -> Path:
    """A new empty directory beside ``target`` (same filesystem), to be put in place by ``replace_dir``."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))


def replace_dir(staged: Path, target: Path) -> Path:
    """Put the directory ``staged`` in place of ``target`` as one unit (the old one, if any, is removed).

    Readers see the old directory or the new one; for a moment between the two renames, none.
    """
    staged, target = Path(staged), Path(target)
    os.chmod(staged, 0o755)  # mkdtemp makes it 0700
    olds = []
    try:
        for attempt in range(20):  # another writer may put its own copy in between: move that away too
            if target.exists():
                old = target.with_name(f".{target.name}.old{os.getpid()}.{time.monotonic_ns()}")
                with contextlib.suppress(FileNotFoundError):
                    os.replace(target, old)
                    olds.append(old)
            try:
                os.replace(staged, target)
                break
            except OSError as exc:
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST) or attempt == 19:
                    raise
    except BaseException:
        if olds and not target.exists():
            with contextlib.suppress(OSError):
                os.replace(olds.pop(), target)
        raise
    finally:
        for old in olds:
            shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(target.parent)
    return target


def file_sha256(path: Path | str) -> str:
    """``sha256:<hex>`` of a file's bytes, read in 1 MiB blocks: how policy files and published files are identified."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return "sha256:" + digest.hexdigest()
