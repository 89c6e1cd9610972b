"""The code part of every cache key: a fingerprint of the package's own source.

``cache_version()`` is what every cache key holds: the version string *and* a fingerprint of the
package's own source, so a change to any module (an estimator fix, say) gives new keys, and
results persisted by the old code are not reused as if they were current. ``reuse_saved()``
says whether saved results may be reused at all. A leaf module beside ``version``.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from rlformulate.version import __version__


def tree_fingerprint(root: Path) -> str:
    """sha256 (16 hex digits) over every ``*.py`` file under ``root``: relative path and bytes, in sorted order.

    Symbolic links are followed: in a source checkout ``rlformulate/flows`` and ``rlformulate/tasks``
    are links to the top-level ``flows/`` and ``tasks/``.
    """
    root = Path(root)
    files = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        dirnames[:] = [d for d in dirnames if d != "__pycache__"]
        files += [Path(dirpath) / f for f in filenames if f.endswith(".py")]
    digest = hashlib.sha256()
    for path in sorted(files, key=lambda p: p.relative_to(root).as_posix()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


@functools.cache
def source_fingerprint() -> str:
    """The fingerprint of the installed ``rlformulate`` package's source, computed once per process."""
    return tree_fingerprint(Path(__file__).resolve().parent)


def cache_version() -> str:
    """``<version>+src.<source fingerprint>``: the code part of every cache key."""
    return f"{__version__}+src.{source_fingerprint()}"


def reuse_saved() -> bool:
    """False under ``rlformulate run --no-reuse`` (``$RLFORMULATE_NO_REUSE``): saved policies and models are recomputed."""
    return os.environ.get("RLFORMULATE_NO_REUSE", "").lower() not in ("1", "true", "yes")
