"""What the tasks read from Prefect's runtime context, as plain data for the library."""

from __future__ import annotations

from prefect.runtime import deployment, flow_run

from rlformulate.session import FlowRun


def current_flow_run() -> FlowRun:
    """The flow run a task runs in: its id, name and, for a scheduled or deployed run, the deployment's name.

    A study flow started by a deployment runs as a subflow of the deployment's run; Prefect's
    deployment context reaches it, so ``deployment`` names the deployment there too.
    """
    return FlowRun(str(flow_run.id or ""), flow_run.name or "", deployment.name)
