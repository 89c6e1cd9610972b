"""One MLflow child run per candidate, shared by every study kind.

A worker gets a :class:`TrackingHandle` (plain strings), runs the candidate's work inside
:func:`in_child_run`, and either returns its ``result.json`` entry or raises
:class:`CandidateFailed`, which carries the child run's id into the fan-in (``failed_entry``).
"""

from __future__ import annotations

from dataclasses import dataclass

from rlformulate import tracking
from rlformulate.data.table import LoggedDataset
from rlformulate.formulation.spaces import StateSpace


@dataclass(frozen=True)
class TrackingHandle:
    """What a worker needs to write to MLflow: plain strings, safe to pass between tasks."""

    tracking_uri: str
    experiment_id: str
    parent_run_id: str
    tags: tuple[tuple[str, str], ...] = ()  # extra tags of the child run, e.g. the worker that ran it


class CandidateFailed(RuntimeError):
    """A candidate's training or evaluation failed; carries its MLflow run id."""

    def __init__(self, candidate: str, message: str, mlflow_run_id: str | None):
        super().__init__(f"{candidate}: {message}")
        self.candidate = candidate
        self.error = message
        self.mlflow_run_id = mlflow_run_id

    def __reduce__(self):
        return (CandidateFailed, (self.candidate, self.error, self.mlflow_run_id))


def in_child_run(cfg, name: str, handle: TrackingHandle, key: str, work, dataset: LoggedDataset | None = None,
                 run_id: str | None = None, keep_open: bool = False) -> dict:
    """Run ``work(recorder)`` inside the candidate's own MLflow child run of the parent run.

    The child run ends FINISHED, FAILED (error attached as the tag ``rlformulate.error``) or
    KILLED (Ctrl-C). Returns the candidate's entry with its run id; raises CandidateFailed.
    ``run_id`` continues a child run an earlier part of the candidate opened (it is marked RUNNING
    again, and takes the handle's tags: ``rlformulate.worker`` names the worker running it now, so a
    run it leaves RUNNING blames the right one; a value an earlier part set is kept as ``<tag>.earlier``).
    ``keep_open`` leaves a successful run RUNNING for a later part. Shared by every study kind.
    """
    uri, new = handle.tracking_uri, run_id is None
    if not new:
        tracking.reopen_run(uri, run_id)
        _retag(uri, run_id, dict(handle.tags))
    else:
        run_id = tracking.start_run(
            uri, handle.experiment_id, run_name=f"{cfg.name}/{name}/{cfg.seed}",
            tags={"rlformulate.candidate": name, "rlformulate.study": cfg.name, "rlformulate.key": key,
                  "rlformulate.seed": cfg.seed, **dict(handle.tags)},
            parent_run_id=handle.parent_run_id,
        )
    try:
        if new:  # what it was run with
            tracking.log_dict(uri, run_id, cfg.model_dump(mode="json", by_alias=True), "config.json")  # as resolved
        if new and dataset is not None:
            tracking.log_dataset(uri, run_id, dataset.frame, str(dataset.path), dataset.name, dataset.fingerprint)
        entry = work(tracking.MLflowRecorder(uri, run_id, timings=cfg.runtime.log_timings))
        entry["mlflow_run_id"] = run_id
        if not keep_open:
            tracking.end_run(uri, run_id, "FINISHED")
        return entry
    except BaseException as exc:
        message = f"{type(exc).__name__}: {exc}"
        interrupted = isinstance(exc, (KeyboardInterrupt, SystemExit))
        try:
            tracking.set_tags(uri, run_id, {"rlformulate.error": message[:5000]})
            tracking.end_run(uri, run_id, "KILLED" if interrupted else "FAILED")
        finally:
            if interrupted:
                raise
        raise CandidateFailed(name, message, run_id) from exc


def run_info_or_none(tracking_uri: str, run_id: str | None) -> dict | None:
    """``tracking.get_run_info`` of ``run_id``, or None when there is no such run."""
    if not run_id or not tracking.run_exists(tracking_uri, run_id):
        return None
    return tracking.get_run_info(tracking_uri, run_id)


def failed_entry(name: str, error: str, run_id: str | None, space: StateSpace | None) -> dict:
    return {
        "name": name,
        "status": "failed",
        "reused": False,
        "mlflow_run_id": run_id,
        "features": space.columns if space else [],
        "ope": {},
        "ground_truth": None,
        "error": error,
    }


def _retag(uri: str, run_id: str, tags: dict[str, str]) -> None:
    """Sets ``tags`` on a continued run, keeping a different earlier value of each as ``<tag>.earlier``."""
    if not tags:
        return
    before = tracking.get_run_info(uri, run_id)["tags"]
    earlier = {f"{k}.earlier": before[k] for k, v in tags.items() if before.get(k, v) != v}
    tracking.set_tags(uri, run_id, {**tags, **earlier})
