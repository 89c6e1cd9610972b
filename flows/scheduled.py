"""The deployment entry point of every study: ``flows/scheduled.py:scheduled_study``.

Scheduled and deployed runs (``rlformulate serve``, ``prefect.yaml``) take JSON parameters, so
this flow takes a config *path* with ``--set``-style overrides, loads and checks it, and runs
the study kind's own flow as a subflow on the task runner the config asks for. Finished
candidates are reused by their keys, as by ``rlformulate run``: on unchanged data a scheduled
run retrains nothing and records a new parent run holding copies; on changed data (a file whose
content changed, a changed collect config) the keys change and the candidates are retrained.

A study with a failed candidate still writes ``result.json`` and picks its winner among the
finished ones, then this flow run ends Failed (``StudyIncomplete``), as ``rlformulate run``
exits 1. The next scheduled run (or ``prefect flow-run retry``) computes only what is missing.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow
from prefect.exceptions import TerminationSignal

from rlformulate.flows.run import artifact_root
from rlformulate.flows.settings import tracking_uri as default_tracking_uri
from rlformulate.runs.execution import interrupt_session
from rlformulate.studies import load_config, registry, validate
from rlformulate.training.epochs import quiet_d3rlpy_logs


class StudyIncomplete(RuntimeError):
    """At least one candidate failed; the study's result was still written."""


@flow(name="scheduled-study", log_prints=True)
def scheduled_study(config: str, overrides: list[str] | None = None, output_dir: str = "outputs",
                    tracking_uri: str | None = None) -> dict:
    """Run the study in ``config`` (a YAML path, relative to the working directory) with ``overrides``.

    ``output_dir`` and ``tracking_uri`` default as on the command line: ``outputs`` and
    ``$MLFLOW_TRACKING_URI`` or ``sqlite:///<output_dir>/mlflow.db``.
    """
    quiet_d3rlpy_logs()
    cfg = load_config(config, overrides)
    print(validate(cfg))
    out = Path(output_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    uri = default_tracking_uri(out, tracking_uri)
    try:
        state = registry.get(cfg.kind).runner()(cfg, out, uri, artifact_root(uri, out))
    except TerminationSignal:  # the run was cancelled or its process stopped: the MLflow runs end KILLED
        interrupt_session(out / cfg.name)
        raise
    result = state.result()  # raises when the study itself failed
    failed = [c["name"] for c in result["candidates"] if c["status"] != "finished"]
    if failed:
        raise StudyIncomplete(f"{len(failed)} of {len(result['candidates'])} candidates failed ({', '.join(failed)}); "
                              f"result.json written with the winner among the finished ones: {result['selected']}")
    return result
