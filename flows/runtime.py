"""Where the flow runs: its task runner, and one local Prefect API shared by worker processes."""

from __future__ import annotations

import multiprocessing
import os
import signal
from contextlib import contextmanager
from typing import Iterator

from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner

from rlformulate.config.study import RuntimeConfig

_SERVERS: list = []  # local API servers started by this process


def task_runner(runtime: RuntimeConfig):
    """Candidates are CPU-bound: worker processes by default, threads on request."""
    if runtime.task_runner == "process":
        return ProcessPoolTaskRunner(max_workers=runtime.workers(), initializer=_ignore_sigint)
    return ThreadPoolTaskRunner(max_workers=runtime.workers())


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the CLI, which marks the runs KILLED and terminates them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def local_api(needed: bool = True) -> Iterator[str | None]:
    """One local Prefect API for this process and its workers.

    With no ``PREFECT_API_URL``, every spawned worker would start its own temporary server
    (FACTS.md measured 13–19 s of overhead); starting one here and exporting its URL lets the
    workers share it. An API the user configured is left alone.
    """
    if not needed or os.environ.get("PREFECT_API_URL"):
        yield os.environ.get("PREFECT_API_URL")
        return
    from prefect.server.api.server import SubprocessASGIServer

    server = SubprocessASGIServer()
    server.start(timeout=int(os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")))
    os.environ["PREFECT_API_URL"] = server.api_url
    _SERVERS.append(server)
    try:
        yield server.api_url
    finally:
        _flush_api_logs()  # otherwise the log handler retries against the stopped server at exit
        os.environ.pop("PREFECT_API_URL", None)
        server.stop()
        _SERVERS.remove(server)


def _flush_api_logs() -> None:
    try:
        from prefect.logging.handlers import APILogWorker

        APILogWorker.drain_all(timeout=10)
    except Exception:  # noqa: BLE001 - best effort: logs are also on the console
        pass


def stop_workers() -> None:
    """Terminate worker processes and the local API (on Ctrl-C, before exiting)."""
    for child in multiprocessing.active_children():
        child.terminate()
    for server in list(_SERVERS):
        server.stop()
