"""The real components some tests need beside Python packages: Chromium, PostgreSQL and a mount namespace.

``make test`` installs Debian's ``chromium``, ``chromium-driver`` and ``postgresql`` when it runs as
root (Makefile, ``browser`` and ``postgres``). Where a component is still missing:

- outside CI its tests skip, and the reason names the component and what installs it
  (``make test`` lists the skips at the end, ``pytest -rs``);
- with ``CI=true`` its tests fail with that message: nothing real may skip in CI.
"""

from __future__ import annotations

import os
import pwd
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import NoReturn

import pytest

POSTGRES_BINARIES = Path("/usr/lib/postgresql")  # Debian's server binaries: /usr/lib/postgresql/<version>/bin


def in_ci() -> bool:
    """Whether the suite runs in CI (``CI=true``, as CI services and ``.ci/run`` set it)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def missing(component: str, fix: str) -> NoReturn:
    """Skip the calling test (outside CI) or fail it (``CI=true``), naming the missing component and its fix."""
    message = f"{component} is missing: {fix}"
    if in_ci():
        pytest.fail(f"{message} (CI=true: a missing component fails its test instead of skipping it)", pytrace=False)
    pytest.skip(message)


def chromium() -> tuple[str, str]:
    """The ``chromium`` and ``chromedriver`` commands (Debian's; never a downloaded browser build)."""
    browser, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (browser and driver):
        absent = " and ".join(name for name, path in (("chromium", browser), ("chromedriver", driver)) if not path)
        missing("Chromium", f"{absent} not on PATH; install Debian's packages as root: "
                "apt-get install chromium chromium-driver (make test does so when it runs as root)")
    return browser, driver


def postgres_bindir(search: Path = POSTGRES_BINARIES) -> Path:
    """The directory of PostgreSQL's server binaries (``initdb``, ``pg_ctl``, ``psql``), as the stack test runs them."""
    fix = ("PostgreSQL's server binaries (initdb, pg_ctl) are not installed; install Debian's package as root: "
           "apt-get install postgresql (make test does so when it runs as root)")
    pg_config = shutil.which("pg_config")
    out = subprocess.run([pg_config, "--bindir"], capture_output=True, text=True) if pg_config else None
    if out is not None and out.returncode == 0 and (Path(out.stdout.strip()) / "initdb").exists():
        bindir = Path(out.stdout.strip())
    else:
        found = sorted(search.glob("*/bin/initdb"))
        if not found:
            missing("PostgreSQL", fix)
        bindir = found[-1].parent
    if os.geteuid() == 0:  # PostgreSQL refuses to run as root: the cluster runs as the package's `postgres` user
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            missing("PostgreSQL", "there is no `postgres` user to run the server as (we are root); "
                    "Debian's postgresql package creates it: apt-get install postgresql")
        if not shutil.which("runuser"):
            missing("PostgreSQL", "runuser is not on PATH (root runs the server as `postgres` with it): "
                    "apt-get install util-linux")
    return bindir


def can_hide_directories() -> bool:
    """Whether this machine lets a process mount over directories in its own mount namespace (root, or user namespaces)."""
    if not shutil.which("unshare"):
        return False
    with tempfile.TemporaryDirectory() as tmp:
        probe = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                                f"mount -t tmpfs tmpfs {shlex.quote(tmp)}"], capture_output=True)
    return probe.returncode == 0


def mount_namespace() -> None:
    """A mount namespace of our own (``unshare --mount``), in which a worker can be shown empty directories."""
    if not can_hide_directories():
        missing("A mount namespace", "unshare --mount cannot mount over a directory here (it needs root, or user "
                "namespaces: sysctl kernel.unprivileged_userns_clone=1; in a container, --privileged or "
                "CAP_SYS_ADMIN); `unshare` itself is in util-linux")
