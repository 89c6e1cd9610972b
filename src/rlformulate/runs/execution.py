"""One execution of a study in MLflow: open or resume its parent run, keep its record on disk.

``<study_dir>/run.json`` records the execution in progress (parent run id, tracking URI,
config, status). An execution that did not complete — a candidate failed, the process was
killed, or Ctrl-C — is resumed by the next ``run`` of the same study or by ``rerun``: its
parent run is reopened, runs left RUNNING by a crash are marked KILLED, finished candidates
are reused and only the rest are computed.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from rlformulate import tracking
from rlformulate.config.sections import StudyBase
from rlformulate.data.table import LoggedDataset
from rlformulate.runs.record import load_record, update_record

# (config, dataset, tracking URI) -> (candidate keys by name, parent-run params); one per study kind
Describe = Callable[[StudyBase, LoggedDataset, str], tuple[dict[str, str], dict]]


class FlowRun(NamedTuple):
    """The orchestrator's run this execution belongs to: plain strings (the flows read them from Prefect)."""

    id: str = ""
    name: str = ""
    deployment: str | None = None  # the deployment that started it (a scheduled or deployed run), if any

    def to_dict(self) -> dict:
        """``result.json``'s ``prefect`` section."""
        return {"flow_run_id": self.id or None, "flow_run_name": self.name or None, "deployment": self.deployment}


@dataclass(frozen=True)
class StudySession:
    """One execution's MLflow parent run and what its candidate tasks need: plain fields, safe to pickle.

    ``open_session`` makes it; the flow hands it to every candidate task (worker processes and
    Dask workers get a pickled copy). On Dask the flow also publishes what its workers may not see
    on their own disk (``rlformulate.runs.remote_workers``) and hands on a copy with ``dataset`` and
    ``files`` set (``dataclasses.replace``).
    """

    tracking_uri: str
    experiment_id: str
    parent_run_id: str
    keys: dict[str, str]  # candidate name -> the key its result is persisted and reused by
    resumed: bool = False  # the parent run is an earlier execution's that did not complete, reopened
    flow_run: FlowRun = FlowRun()
    dataset: dict | None = None  # the logged table published by content (``publish_dataset``), or None
    files: dict[str, dict] = field(default_factory=dict)  # flow path -> the file published by content

    def mlflow_info(self) -> dict:
        """``result.json``'s ``mlflow`` section."""
        return {"tracking_uri": self.tracking_uri, "experiment_id": self.experiment_id,
                "parent_run_id": self.parent_run_id}

    def prefect_info(self) -> dict:
        """``result.json``'s ``prefect`` section."""
        return self.flow_run.to_dict()


def resumable_parent(study_dir: Path, tracking_uri: str) -> str | None:
    """The parent run of this study's last execution, if it did not complete."""
    record = load_record(study_dir)
    if not record or record.get("status") == "complete" or record.get("tracking_uri") != tracking_uri:
        return None
    if record.get("status") == "running" and _alive_elsewhere(record):
        return None  # another execution of this study is running now: this one gets its own parent run
    # only "run not found" (the store was reset, the run deleted) starts afresh; a locked store is
    # retried, and an error that remains is raised: a new parent run would split the execution in two
    return record["parent_run_id"] if tracking.run_exists(tracking_uri, record["parent_run_id"]) else None


def _alive_elsewhere(record: dict) -> bool:
    """Whether the process that recorded ``record`` is another one, still running on this machine."""
    pid = record.get("pid")
    if not pid or pid == os.getpid() or record.get("host") != socket.gethostname():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def open_session(
    cfg: StudyBase,
    dataset: LoggedDataset,
    tracking_uri: str,
    artifact_root: str | None,
    study_dir: Path,
    flow_run: FlowRun = FlowRun(),
    parent_run_id: str | None = None,
    *,
    describe: Describe,
) -> StudySession:
    """Start (or resume) the parent run; returns the handles the candidate tasks need.

    ``describe`` is the study kind's: it gives each candidate's key and the parent run's params.
    """
    keys, plan_params = describe(cfg, dataset, tracking_uri)
    exp = tracking.get_or_create_experiment(tracking_uri, cfg.name, artifact_root)
    parent = parent_run_id or resumable_parent(study_dir, tracking_uri)
    resumed = parent is not None
    if resumed:
        tracking.reopen_run(tracking_uri, parent)
        _close_leftovers(tracking_uri, exp, parent, keys)
    else:
        parent = tracking.start_run(
            tracking_uri, exp, run_name=f"{cfg.name}/{flow_run.name or 'run'}",
            tags={"rlformulate.study": cfg.name, "rlformulate.kind": cfg.kind, "rlformulate.seed": cfg.seed},
        )
    tracking.set_tags(tracking_uri, parent, {"prefect.flow_run_id": flow_run.id,
                                             "prefect.deployment": flow_run.deployment or ""})
    if not resumed:  # MLflow params and inputs are immutable; a resumed parent keeps its first ones
        tracking.log_dataset(tracking_uri, parent, dataset.frame, str(dataset.path), dataset.name, dataset.fingerprint)
        tracking.log_params(tracking_uri, parent, {
            "dataset.fingerprint": dataset.fingerprint, "dataset.path": str(dataset.path),
            **plan_params, "gamma": cfg.gamma, "seed": cfg.seed,
        })
    tracking.log_dict(tracking_uri, parent, cfg.model_dump(mode="json", by_alias=True), "config.json")
    update_record(study_dir, study=cfg.name, status="running", parent_run_id=parent, experiment_id=exp,
                  tracking_uri=tracking_uri, config=cfg.model_dump(mode="json", by_alias=True),
                  pid=os.getpid(), host=socket.gethostname())
    return StudySession(tracking_uri, exp, parent, keys, resumed, flow_run)


def _close_leftovers(uri: str, exp: str, parent: str, keys: dict[str, str]) -> None:
    """Runs a crash left RUNNING become KILLED; finished runs whose config changed are superseded."""
    for run in tracking.child_runs(uri, exp, parent):
        name = run["tags"].get("rlformulate.candidate")
        if run["status"] == "RUNNING":
            tracking.set_tags(uri, run["run_id"], {"rlformulate.error": "interrupted: the process stopped"})
            tracking.end_run(uri, run["run_id"], "KILLED")
        elif run["status"] == "FINISHED" and run["tags"].get("rlformulate.key") != keys.get(name):
            tracking.set_tags(uri, run["run_id"], {"rlformulate.superseded": "config changed; run again"})
            tracking.end_run(uri, run["run_id"], "KILLED")


def attach_reused(entry: dict, session: StudySession, cfg: StudyBase) -> dict:
    """A reused result must have its FINISHED child under *this* parent run: copy it if needed."""
    entry = {**entry, "reused": True}
    source = entry.get("mlflow_run_id")
    if not source:
        return entry
    info = tracking.get_run_info(session.tracking_uri, source)
    if info["tags"].get("mlflow.parentRunId") == session.parent_run_id and info["status"] == "FINISHED":
        return entry
    entry["mlflow_run_id"] = tracking.copy_run(
        session.tracking_uri, source, session.experiment_id, session.parent_run_id,
        run_name=f"{cfg.name}/{entry['name']}/{cfg.seed}", tags={"rlformulate.reused_from": source},
    )
    tracking.log_dict(session.tracking_uri, entry["mlflow_run_id"], cfg.model_dump(mode="json", by_alias=True),
                      "config.json")  # a copy has no artifacts of its source: the config it now belongs to
    return entry


def end_stale_children(session: StudySession) -> dict[str, str]:
    """At fan-in, when no task runs any more: children still RUNNING lost their worker (a killed Dask worker
    or process). They end KILLED, with the error; returns ``{candidate: run_id}`` of those runs."""
    uri, out = session.tracking_uri, {}
    for run in tracking.child_runs(uri, session.experiment_id, session.parent_run_id, status="RUNNING"):
        worker = run["tags"].get("rlformulate.worker", "its worker")
        tracking.set_tags(uri, run["run_id"], {"rlformulate.error": f"interrupted: {worker} stopped during the run"})
        tracking.end_run(uri, run["run_id"], "KILLED")
        out[run["tags"].get("rlformulate.candidate", "")] = run["run_id"]
    return out


def interrupt_session(study_dir: Path) -> None:
    """Ctrl-C: the parent and any child still RUNNING end KILLED; the record says so."""
    record = load_record(study_dir)
    if not record or record.get("status") != "running" or _alive_elsewhere(record):
        return  # nothing running, or the latest execution is another process's
    uri, exp, parent = record["tracking_uri"], record["experiment_id"], record["parent_run_id"]
    for run in tracking.child_runs(uri, exp, parent, status="RUNNING"):
        tracking.end_run(uri, run["run_id"], "KILLED")
    tracking.end_run(uri, parent, "KILLED")
    update_record(study_dir, parent_run_id=parent, status="interrupted")
