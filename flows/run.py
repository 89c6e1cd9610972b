"""The run path of ``rlformulate run`` and ``rerun``: the study's flow on its task runner, with signal handling.

``execute`` starts the local Prefect API the worker processes share, runs the flow the study
kind registered, and prints the ranked table. Ctrl-C or SIGTERM marks the parent and running
child runs KILLED, terminates the workers and exits with 128 + the signal number.
"""

from __future__ import annotations

import os
import signal
import sys
from contextlib import nullcontext
from pathlib import Path

import torch
from prefect.exceptions import TerminationSignal

from rlformulate.config.load import ConfigError
from rlformulate.flows.progress import LiveProgress
from rlformulate.flows.runtime import check_scheduler, local_api, stop_workers
from rlformulate.flows.settings import configure_prefect
from rlformulate.flows.settings import tracking_uri as default_tracking_uri
from rlformulate.runs.execution import interrupt_session
from rlformulate.studies import load_config, registry, render
from rlformulate.training.epochs import quiet_d3rlpy_logs

EXIT_OK, EXIT_FAILED = 0, 1


def artifact_root(uri: str, out: Path) -> str | None:
    """Local stores keep artifacts in <output-dir>/mlartifacts; a server decides for itself."""
    return (out / "mlartifacts").as_uri() if uri.startswith("sqlite:") else None


def run_flow(cfg, out: Path, uri: str, parent_run_id: str | None = None):
    """The flow ``cfg``'s kind registered, on its task runner, with the local API its workers share. Its final state.

    A Dask scheduler the config names is asked first: a wrong address fails in seconds, before the API starts.
    """
    if cfg.runtime.task_runner == "dask" and cfg.runtime.dask.address:
        check_scheduler(cfg.runtime.dask.address)
    with local_api(needed=cfg.runtime.task_runner in ("process", "dask")):  # workers in other processes share it
        return registry.get(cfg.kind).runner()(cfg, out, uri, artifact_root(uri, out), parent_run_id)


def run_study(config, output_dir: str | Path = "outputs", tracking_uri: str | None = None,
              parent_run_id: str | None = None) -> dict:
    """Run a study from Python: ``config`` is a loaded config or a YAML path. Returns its ``result.json``.

    The MLflow store defaults as on the command line (``$MLFLOW_TRACKING_URI``, else
    ``sqlite:///<output_dir>/mlflow.db``); Prefect uses the settings this process started with (the
    CLI sets ``PREFECT_HOME`` under the output directory before importing Prefect). Raises the flow's
    exception when the study itself fails; failed candidates are reported in the result, as by the CLI.
    """
    cfg = load_config(config) if isinstance(config, (str, Path)) else config
    out = Path(output_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    configure_prefect(out)
    return run_flow(cfg, out, default_tracking_uri(out, tracking_uri), parent_run_id).result()


def execute(cfg, out: Path, uri: str, parent_run_id: str | None = None) -> int:
    """Run the study ``cfg`` declares; returns the exit code (0 every candidate finished, 1 otherwise).

    Call ``rlformulate.flows.settings.configure_prefect(out)`` before importing this module.
    """
    torch.set_num_threads(cfg.runtime.torch_threads)
    quiet_d3rlpy_logs()

    def stop(signum, frame=None):  # Ctrl-C or SIGTERM: mark the runs KILLED, stop the workers, exit 128 + signum
        name = signal.Signals(signum).name
        print(f"\nrlformulate: {name}; marking the study's runs KILLED", file=sys.stderr)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            interrupt_session(out / cfg.name)
        finally:
            stop_workers()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(128 + signum)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)  # outside the flow; inside it, Prefect's bridge raises TerminationSignal
    live = LiveProgress(cfg, out / cfg.name) if cfg.runtime.bars() and sys.stdout.isatty() else nullcontext()
    try:
        with live:
            state = run_flow(cfg, out, uri, parent_run_id)
    except TerminationSignal as exc:  # SIGTERM inside the flow; PromptProcessPool has stopped the workers
        stop(exc.signal)
    if not state.is_completed():
        exc = state.result(raise_on_failure=False)
        if isinstance(exc, ConfigError):
            raise exc
        print(f"rlformulate: the study failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    result = state.result()
    render(result)
    print(f"result: {out / cfg.name / 'result.json'}\nmlflow: {uri}  (rlformulate ui --output-dir {out})")
    return EXIT_OK if all(e["status"] == "finished" for e in result["candidates"]) else EXIT_FAILED
