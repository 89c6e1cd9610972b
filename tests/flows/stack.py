"""Real servers on loopback for the tests: Prefect, MLflow and a throwaway PostgreSQL cluster.

The commands come from ``docker-compose.yml`` itself (with Compose's ``${VAR:-default}``
interpolation), so the native stack test runs what the compose services run.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import yaml

from tests.components import can_hide_directories, postgres_bindir  # noqa: F401 (re-exported)

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
_VAR = re.compile(r"\$\$|\$\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?[-?])([^}]*))?\}")


def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's interpolation: ``$$``, ``${VAR}``, ``${VAR:-default}``, ``${VAR-default}``, ``${VAR:?error}``."""

    def one(m: re.Match) -> str:
        if m.group(0) == "$$":
            return "$"
        name, op, arg = m.group(1), m.group(2), m.group(3)
        value = env.get(name)
        if op in (":-", ":?") and not value or op in ("-", "?") and value is None:
            if op.endswith("?"):
                raise KeyError(f"{name}: {arg}")
            return arg
        return value or ""

    return _VAR.sub(one, text)


def service_command(name: str, env: dict[str, str]) -> list[str]:
    cmd = compose()["services"][name]["command"]
    return [interpolate(a, env) for a in (shlex.split(cmd) if isinstance(cmd, str) else cmd)]


def service_environment(name: str, env: dict[str, str]) -> dict[str, str]:
    return {k: interpolate(str(v), env) for k, v in (compose()["services"][name].get("environment") or {}).items()}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_http(url: str, proc: subprocess.Popen, log: Path, timeout: float = 180) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        if proc.poll() is not None:
            raise RuntimeError(f"{url}: the server exited ({proc.returncode}):\n{log.read_text()[-3000:]}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"{url}: no answer in {timeout} s:\n{log.read_text()[-3000:]}")
        time.sleep(0.5)


@contextmanager
def service(cmd: list[str], env: dict[str, str], log: Path, cwd: Path | None = None):
    """A server process from ``cmd`` (its executable taken from this venv), stopped on exit."""
    with Server(cmd, env, log, cwd) as server:
        yield server.proc


class Server:
    """A server process that a test can kill and start again (same command, environment, port and log)."""

    def __init__(self, cmd: list[str], env: dict[str, str], log: Path, cwd: Path | None = None):
        self.cmd, self.env, self.log, self.cwd = cmd, env, log, cwd
        self.proc: subprocess.Popen | None = None

    def start(self) -> subprocess.Popen:
        exe = BIN / self.cmd[0] if (BIN / self.cmd[0]).exists() else shutil.which(self.cmd[0])
        with open(self.log, "ab") as fh:
            self.proc = subprocess.Popen([str(exe), *self.cmd[1:]], env={**os.environ, **self.env}, stdout=fh,
                                         stderr=subprocess.STDOUT, cwd=self.cwd, start_new_session=True)
        return self.proc

    def kill(self) -> None:
        """SIGKILL to the server and every process it started (its session), as when its container dies."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()

    def stop(self) -> None:
        """SIGTERM, then SIGKILL what is left after 30 s (``docker stop``)."""
        _stop_group(self.proc)

    def __enter__(self) -> Server:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def session_usage(leader: int) -> tuple[int, int, float]:
    """``(RSS, PSS, CPU seconds)``, summed over the live processes of ``leader``'s session (a server and its workers)
    and its children (PostgreSQL's backends each start a session of their own).

    PSS shares each shared page among the processes that map it, so it does not count PostgreSQL's
    shared buffers once per backend as the RSS sum does. CPU is user + system time so far.
    """
    rss = pss = 0
    cpu = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if leader not in (int(fields[3]), int(fields[1])):  # fields 6 and 4 of /proc/<pid>/stat: session, parent
                continue
            rollup = (stat.parent / "smaps_rollup").read_text().splitlines()
            cpu += (int(fields[11]) + int(fields[12])) / tick  # fields 14 and 15: utime, stime
        except (OSError, IndexError, ValueError):
            continue  # the process exited meanwhile
        for line in rollup:
            key, _, value = line.partition(":")
            if key in ("Rss", "Pss"):
                kb = int(value.split()[0]) * 1024
                rss, pss = (rss + kb, pss) if key == "Rss" else (rss, pss + kb)
    return rss, pss, cpu


def _stop_group(proc: subprocess.Popen) -> None:
    """Stop a server and every process it started (its own session): ``mlflow ui`` leaves uvicorn workers, a job
    runner and huey consumers behind when only its first process is stopped."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # what is left of the group, the first process included
    except ProcessLookupError:
        pass
    proc.wait()


@contextmanager
def prefect_server(home: Path, env: dict[str, str] | None = None):
    """``prefect server start`` on 127.0.0.1 (SQLite under ``home`` unless ``env`` names a database)."""
    home.mkdir(parents=True, exist_ok=True)
    port = free_port()
    full = {"PREFECT_HOME": str(home), "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
            "PREFECT_SERVER_SERVICES_SCHEDULER_LOOP_SECONDS": "2", **(env or {})}
    cmd = ["prefect", "server", "start", "--host", "127.0.0.1", "--port", str(port), "--no-ui", "--analytics-off"]
    with service(cmd, full, home / "server.log") as proc:
        url = f"http://127.0.0.1:{port}/api"
        wait_http(f"{url}/health", proc, home / "server.log")
        yield url


class Cluster(NamedTuple):
    """What ``postgres_cluster`` yields."""

    port: int
    password: str
    sql: Callable[..., str]  # sql(statement, db="postgres") -> psql's unaligned output
    restart: Callable[[], None]  # pg_ctl restart -m fast: every connection is closed
    postmaster: Callable[[], int]  # the server's pid (its session holds every backend)


@contextmanager
def postgres_cluster():
    """A throwaway PostgreSQL cluster on 127.0.0.1, run as the `postgres` user when we are root.

    Yields a :class:`Cluster`; the databases are made as the compose file's postgres
    service makes them (``POSTGRES_DB=prefect`` and ``docker/postgres-init.sql``).
    """
    bindir = postgres_bindir()  # skips, or fails under CI=true, naming PostgreSQL when it is missing
    as_user = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    base = Path(tempfile.mkdtemp(prefix="rlf-pg-"))
    base.chmod(0o755)
    if as_user:
        shutil.chown(base, "postgres", "postgres")
    data, port, password = base / "data", free_port(), "stack-test-pw"
    pwfile = base / "pw"
    pwfile.write_text(password)
    if as_user:
        shutil.chown(pwfile, "postgres", "postgres")

    def run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess:
        return subprocess.run([*as_user, *cmd], capture_output=True, text=True, check=check, cwd=base)

    def pg_ctl(action: str, *extra: str) -> None:
        run(str(bindir / "pg_ctl"), "-D", str(data), "-l", str(base / "postgres.log"), "-w", "-t", "60", "-o",
            f"-p {port} -k {base} -c listen_addresses=127.0.0.1", *extra, action)

    def postmaster() -> int:
        return int((data / "postmaster.pid").read_text().split()[0])

    try:
        run(str(bindir / "initdb"), "-D", str(data), "-U", "postgres", "--auth=scram-sha-256",
            f"--pwfile={pwfile}", "-E", "UTF8")
        pg_ctl("start")
        env = {"PGPASSWORD": password}

        def sql(statement: str, db: str = "postgres") -> str:
            out = subprocess.run([str(bindir / "psql"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", "-d", db,
                                  "-At", "-v", "ON_ERROR_STOP=1", "-c", statement], capture_output=True, text=True,
                                 env={**os.environ, **env})
            if out.returncode:
                raise RuntimeError(f"psql: {out.stderr}")
            return out.stdout.strip()

        sql("CREATE DATABASE prefect")
        for statement in (ROOT / "docker/postgres-init.sql").read_text().split(";"):
            body = "\n".join(line for line in statement.splitlines() if not line.strip().startswith("--")).strip()
            if body:
                sql(body)
        yield Cluster(port, password, sql, lambda: pg_ctl("restart", "-m", "fast"), postmaster)
    finally:
        run(str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop", check=False)
        shutil.rmtree(base, ignore_errors=True)


@contextmanager
def mlflow_server(root: Path):
    """``mlflow server --serve-artifacts`` on 127.0.0.1: SQLite and the artifacts under ``root``; yields its URI."""
    root.mkdir(parents=True, exist_ok=True)
    port = free_port()
    cmd = ["mlflow", "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
           "--backend-store-uri", f"sqlite:///{root / 'mlflow.db'}",
           "--serve-artifacts", "--artifacts-destination", str(root / "artifacts")]
    with service(cmd, {}, root / "server.log", cwd=root) as proc:
        uri = f"http://127.0.0.1:{port}"
        wait_http(f"{uri}/health", proc, root / "server.log")
        yield uri


@contextmanager
def dask_scheduler(log: Path, env: dict[str, str] | None = None):
    """``dask scheduler`` on 127.0.0.1 (the compose file's dask-scheduler service, on loopback); yields its address."""
    port = free_port()
    cmd = ["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"]
    with service(cmd, env or {}, log):
        yield f"tcp://127.0.0.1:{port}"


@contextmanager
def dask_worker(address: str, cwd: Path, env: dict[str, str], hide: list[Path] = ()):
    """``dask worker`` (a nanny and one single-threaded worker process) started in ``cwd``.

    ``hide``: directories this worker must not see, each covered by an empty tmpfs in a mount
    namespace of its own (``unshare``), as on a machine that shares no disk with them.
    """
    cwd.mkdir(parents=True, exist_ok=True)
    cmd = [str(BIN / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1", "--dashboard-address", ":0"]
    if hide:
        mounts = " && ".join(f"mount -t tmpfs tmpfs {shlex.quote(str(d))}" for d in hide)
        cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c", f'{mounts} && exec "$@"', "sh", *cmd]
    with service(cmd, env, cwd / "worker.log", cwd=cwd) as proc:
        yield proc


def wait_for_workers(address: str, n: int, timeout: float = 60) -> dict[str, dict]:
    """The scheduler's workers once ``n`` have registered: ``{address: info}``."""
    from distributed import Client

    with Client(address, timeout=timeout) as client:
        client.wait_for_workers(n, timeout=timeout)
        return client.scheduler_info()["workers"]
