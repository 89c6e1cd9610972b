"""Live progress of a running study on a terminal: one line per candidate with its stage, and an overall bar.

The stages are read from where every worker already writes, whatever runs it (a process pool,
threads, a remote worker): the execution record ``run.json`` and the MLflow child runs. A
candidate is *queued* until its child run exists, then *training* (CQL epochs logged) and *FQE*
(FQE epochs logged) with the share of epochs done, and *done*, *reused* or *failed* when its run
ends. Before the parent run exists the study is *collecting* its data. Off a terminal nothing
is drawn: the workers' log lines (one per epoch and per result) are the progress.
"""

from __future__ import annotations

import threading
from pathlib import Path

from rich.console import Console
from rich.live import Live
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
from rich.table import Table

from rlformulate import tracking
from rlformulate.runs.record import load_record

FINAL = ("done", "reused", "failed")


def _epochs(settings) -> int:
    return max(1, settings.n_steps // settings.n_steps_per_epoch) if settings is not None else 1


def candidate_names(cfg) -> list[str]:
    return [c.name for c in (getattr(cfg, "candidates", None) or getattr(cfg, "policies", []))]


def stages(cfg, study_dir: Path, parent_run_id: str | None = None) -> dict[str, str]:
    """``{candidate: stage}`` of the study's execution in progress, read from run.json and MLflow."""
    names = candidate_names(cfg)
    record = load_record(study_dir) or {}
    parent = parent_run_id or (record.get("parent_run_id") if record.get("status") == "running" else None)
    if not parent:
        return dict.fromkeys(names, "collecting")
    uri, exp = record["tracking_uri"], record["experiment_id"]
    runs: dict[str, dict] = {}
    for run in tracking.child_runs(uri, exp, parent):  # oldest first: a retry's later attempt wins
        runs[run["tags"].get("rlformulate.candidate", "")] = run
    cql, fqe = _epochs(getattr(cfg, "train", None)), _epochs(cfg.ope.fqe)
    out = {}
    for name in names:
        run = runs.get(name)
        if run is None:
            out[name] = "queued"
        elif run["status"] == "FINISHED":
            out[name] = "reused" if "rlformulate.reused_from" in run["tags"] else "done"
        elif run["status"] in ("FAILED", "KILLED"):
            out[name] = "failed"
        else:
            keys = set(run["metrics"])
            fqe_keys = sorted(k for k in keys if k.startswith("fqe") and k.endswith(".loss"))
            if fqe_keys:
                seen = len(tracking.metric_histories(uri, run["run_id"], fqe_keys[-1:])[fqe_keys[-1]])
                out[name] = f"FQE {min(100, 100 * seen // fqe):d}%"
            elif "cql.loss" in keys:
                seen = len(tracking.metric_histories(uri, run["run_id"], ["cql.loss"])["cql.loss"])
                out[name] = f"training {min(100, 100 * seen // cql):d}%"
            else:
                out[name] = "training 0%"
    return out


def _view(cfg, current: dict[str, str]) -> Table:
    grid = Table.grid(padding=(0, 2))
    for name, stage in current.items():
        style = {"done": "green", "reused": "cyan", "failed": "red"}.get(stage, "yellow")
        grid.add_row(name, f"[{style}]{stage}[/{style}]")
    bar = Progress(TextColumn(f"{cfg.name}"), BarColumn(), MofNCompleteColumn())
    bar.add_task("", total=len(current), completed=sum(s in FINAL for s in current.values()))
    outer = Table.grid()
    outer.add_row(grid)
    outer.add_row(bar)
    return outer


class LiveProgress:
    """Redraws the stages every ``interval`` seconds in a background thread, while the flow runs."""

    def __init__(self, cfg, study_dir: Path, console: Console | None = None, interval: float = 2.0):
        self.cfg, self.study_dir, self.interval = cfg, Path(study_dir), interval
        self.console = console or Console(stderr=True)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> LiveProgress:
        self._thread = threading.Thread(target=self._loop, name="rlformulate-progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def _loop(self) -> None:
        with Live(console=self.console, refresh_per_second=2, transient=True) as live:
            while not self._stop.is_set():
                try:
                    live.update(_view(self.cfg, stages(self.cfg, self.study_dir)))
                except Exception:  # noqa: BLE001 - the store is busy or not created yet: try again
                    pass
                self._stop.wait(self.interval)
