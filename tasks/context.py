"""What the tasks read from Prefect's runtime context and from the machine they run on, as plain data for the library."""

from __future__ import annotations

import os
import socket

from prefect.runtime import deployment, flow_run

from rlformulate.runs.child_runs import TrackingHandle
from rlformulate.runs.execution import FlowRun, StudySession


def current_flow_run() -> FlowRun:
    """The flow run a task runs in: its id, name and, for a scheduled or deployed run, the deployment's name.

    A study flow started by a deployment runs as a subflow of the deployment's run; Prefect's
    deployment context reaches it, so ``deployment`` names the deployment there too.
    """
    return FlowRun(str(flow_run.id or ""), flow_run.name or "", deployment.name)


def current_worker() -> str:
    """Who runs this task: the Dask worker's address (``tcp://host:port``) on Dask, else ``host:pid``."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):  # not on a Dask worker
        return f"{socket.gethostname()}:{os.getpid()}"


def tracking_handle(session: StudySession) -> TrackingHandle:
    """The candidate's MLflow handle; its child run is tagged ``rlformulate.worker`` with :func:`current_worker`."""
    return TrackingHandle(session.tracking_uri, session.experiment_id, session.parent_run_id,
                          tags=(("rlformulate.worker", current_worker()),))
