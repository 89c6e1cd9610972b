"""Where the flow runs: its task runner, and one local Prefect API shared by worker processes."""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

from prefect.exceptions import ExternalSignal, UnfinishedRun
from prefect.settings import PREFECT_API_URL, temporary_settings
from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import RuntimeConfig
from rlformulate.runs.child_runs import CandidateFailed, failed_entry
from rlformulate.runs.execution import StudySession, attach_reused, end_stale_children
from rlformulate.runs.remote_workers import (
    localize_policy,
    publish_dataset,
    publish_files,
)
from rlformulate.training.epochs import TrainingDiverged

_SERVERS: list = []  # local API servers started by this process
LOG = logging.getLogger("rlformulate")


def task_runner(runtime: RuntimeConfig):
    """Candidates are CPU-bound: worker processes by default, threads or a Dask cluster on request.

    The thread runner runs one task at a time. numpy's and torch's global random generators, which
    ``d3rlpy.seed`` seeds and d3rlpy draws from (replay batches, network initialisation), exist once
    per process: candidates in concurrent threads drew from each other's streams, so the same
    config and seed gave other numbers at every run (measured: FQE 0.9327 and then 0.9158 for the
    same tiny candidate). One at a time, each fit's draws are its own, and the numbers are the
    process runner's, bit for bit (tests/flows/test_reproducibility.py).
    """
    if runtime.task_runner == "process":
        return PromptProcessPool(max_workers=runtime.workers(), initializer=_ignore_sigint)
    if runtime.task_runner == "dask":
        return dask_runner(runtime)
    if (runtime.max_workers or 1) > 1:
        LOG.warning("runtime.task_runner 'thread' runs one candidate at a time (runtime.max_workers %d is not used): "
                    "threads share numpy's and torch's random generators, so concurrent candidates would not be "
                    "reproducible; task_runner 'process' runs them in parallel", runtime.max_workers)
    return ThreadPoolTaskRunner(max_workers=1)


def dask_runner(runtime: RuntimeConfig):
    """prefect-dask's DaskTaskRunner on ``runtime.dask``: an existing scheduler, or a local cluster of processes.

    A scheduler that does not answer is a ConfigError (exit 2) before anything runs. The workers
    set ``runtime.torch_threads`` in every task, as the process pool's do.
    """
    try:
        from prefect_dask import DaskTaskRunner
    except ImportError:
        raise ConfigError("runtime.task_runner: 'dask' needs prefect-dask; install it with "
                          "pip install 'rlformulate[dask]'") from None
    cfg = runtime.dask
    if cfg.address:
        check_scheduler(cfg.address)
        return DaskTaskRunner(address=cfg.address)
    keep_glibc_malloc_default()
    return DaskTaskRunner(cluster_class="distributed.LocalCluster", cluster_kwargs={
        "n_workers": cfg.n_workers or runtime.workers(), "threads_per_worker": cfg.threads_per_worker,
        "processes": True, "dashboard_address": None})


# Dask's nanny sets this before it spawns a worker (``distributed.nanny.pre-spawn-environ``). Setting
# any malloc threshold turns off glibc's dynamic mmap threshold, so every tensor of 128 KiB or more
# (a batch of 256 x 128 floats) is mmapped and unmapped again: measured on a 256-batch Q-update,
# 31 -> 975 page faults and 0.11 -> 1.2 ms of system time per step (3.4 ms of user time).
MALLOC_TRIM_KEY = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"


def keep_glibc_malloc_default() -> None:
    """Unset ``MALLOC_TRIM_THRESHOLD_`` for the local cluster's workers (None unsets it in Dask's config).

    Workers the user starts (``dask worker``) read their own Dask config: the image installs
    docker/dask.yaml (``MALLOC_TRIM_THRESHOLD_: null``) in /etc/dask; elsewhere put it there too.
    """
    import dask

    dask.config.set({MALLOC_TRIM_KEY: None})


def check_scheduler(address: str, timeout: float = 10.0) -> None:
    """Raise ConfigError naming ``runtime.dask.address`` unless a Dask scheduler answers there."""
    from distributed import Client

    try:
        with Client(address, timeout=timeout):
            return
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"runtime.dask.address {address!r}: no Dask scheduler answered within {timeout:g} s "
                          f"({type(exc).__name__}: {exc}); start one (dask scheduler) or set the address to "
                          "null for a local cluster") from None


class PromptProcessPool(ProcessPoolTaskRunner):
    """Prefect's process pool, except that a termination does not wait for the running tasks.

    On SIGTERM (a scheduler or ``kill`` stopping the run), Prefect's flow engine raises
    ``TerminationSignal`` in the flow, and the stock pool's exit then waits for every running task
    to finish: a CQL fit can take many minutes. Here an exit on a termination (Prefect's
    ``ExternalSignal``s, ``KeyboardInterrupt``) terminates the workers first; the run path then marks
    the study's MLflow runs KILLED (``rlformulate.flows.run``).
    """

    def __exit__(self, exc_type, exc_value, traceback) -> None:
        if exc_type is not None and issubclass(exc_type, (ExternalSignal, KeyboardInterrupt)):
            terminate_workers()
        super().__exit__(exc_type, exc_value, traceback)


def run_study_flow(study_flow, config, output_dir: Path, tracking_uri: str, artifact_root: str | None,
                   parent_run_id: str | None = None):
    """Run a study flow with the task runner its config asks for. Returns the flow's final state."""
    return study_flow.with_options(task_runner=task_runner(config.runtime))(
        config=config, output_dir=str(output_dir), tracking_uri=tracking_uri,
        artifact_root=artifact_root, parent_run_id=parent_run_id, return_state=True,
    )


def for_workers(config, dataset, session: StudySession, artifact_root: str | None, files=()) -> StudySession:
    """The session the candidate tasks get. On Dask it also names the dataset, and the other ``files`` the flow
    prepared for every task, published by content (``rlformulate.runs.remote_workers``): workers that do not see
    the flow's paths fetch them from MLflow."""
    if config.runtime.task_runner != "dask":
        return session
    return replace(session, dataset=publish_dataset(dataset, session.tracking_uri, artifact_root),
                   files=publish_files([f for f in files if f], session.tracking_uri, artifact_root))


def gather(names: list[str], futures, session: StudySession, config, what: str,
           space_of: Callable[[str], object] = lambda name: None, study_dir: str | None = None) -> list[dict]:
    """Fan in, in the order of ``names``: each finished task's entry, and a failed entry for each failure.

    An entry reused from an earlier execution (a ``Cached`` state) is attached to this one. A
    failure never raises here: its error, and the MLflow run it left behind, go into its entry.
    A policy saved on a worker that shares no disk with the flow is downloaded into ``study_dir``.
    Each finished task returned a :class:`~rlformulate.tasks.results.CandidateEntry`.
    """
    entries, stale = [], end_stale_children(session)
    for name, future in zip(names, futures):
        state = future.state
        if state.is_completed():
            entry = future.result().entry
            if study_dir:
                entry = localize_policy(entry, Path(study_dir), session.tracking_uri)
            entries.append(attach_reused(entry, session, config) if state.name == "Cached" else entry)
            continue
        try:
            exc = state.result(raise_on_failure=False)
        except UnfinishedRun:  # never ran to an end: its Dask worker died (KilledWorker), or it could not be loaded
            exc = _lost(future, state)
        run_id = exc.mlflow_run_id if isinstance(exc, CandidateFailed) else stale.get(name)
        error = exc.error if isinstance(exc, CandidateFailed) else f"{type(exc).__name__}: {exc}"
        print(f"{what} {name} failed: {error}")
        entries.append(failed_entry(name, error, run_id, space_of(name)))
    return entries


def _lost(future, state) -> Exception:
    """Why a task has no final state: the Dask future's own error (e.g. ``KilledWorker``), else the state it stopped in."""
    wrapped = getattr(future, "wrapped_future", None)
    if wrapped is not None and wrapped.status == "error":
        return wrapped.exception()
    return RuntimeError(f"the task stopped in state {state.type.value}: {state.message or 'no message'}")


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
        # also in Prefect's settings context: prefect-dask sends that context to Dask workers, which inherit no env
        with temporary_settings(updates={PREFECT_API_URL: server.api_url}):
            yield server.api_url
    finally:
        _flush_api_logs()  # otherwise the log handler retries against the stopped server at exit
        os.environ.pop("PREFECT_API_URL", None)
        server.stop()
        _SERVERS.remove(server)


def retry_unless_diverged(task, task_run, state) -> bool:
    """Prefect's ``retry_condition_fn`` of the candidate tasks: no retry for a diverged candidate.

    ``TrainingDiverged`` is deterministic (same data, seed and config diverge again), so retrying
    it only spends the budget; any other failure (a lost worker, a locked store) is retried.
    """
    exc = state.result(raise_on_failure=False) if state is not None else None
    seen = set()
    while isinstance(exc, BaseException) and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, TrainingDiverged) or (isinstance(exc, CandidateFailed)
                                                 and exc.error.startswith(f"{TrainingDiverged.__name__}:")):
            return False
        exc = exc.__cause__ or exc.__context__
    return True


def _flush_api_logs() -> None:
    """Send the logs still queued for the Prefect API before its server stops.

    A failure is said on stderr (the logs are also on the console), not swallowed.
    """
    from prefect.logging.handlers import APILogWorker

    try:
        APILogWorker.drain_all(timeout=10)
    except Exception as exc:  # noqa: BLE001 - the run's outcome does not depend on it; say so and go on
        print(f"rlformulate: could not send the last log lines to the Prefect API: {type(exc).__name__}: {exc}",
              file=sys.stderr)


def terminate_workers() -> None:
    """Terminate this process's worker processes."""
    for child in multiprocessing.active_children():
        child.terminate()


def stop_workers() -> None:
    """Terminate worker processes and the local API (on Ctrl-C, before exiting)."""
    terminate_workers()
    for server in list(_SERVERS):
        server.stop()
