"""Fan-in shared by every study kind: tag the parent run, register the champion, write ``result.json``.

Each kind builds its own result (``rlformulate.studies.<kind>.results``) and records it through these.
"""

from __future__ import annotations

import io
from pathlib import Path

from rich.console import Console

from rlformulate import tracking
from rlformulate.plotting import plot_training_curves
from rlformulate.records import execution_dir, update_record, write_json_atomic


def open_record(result: dict, columns: list[str], order_by: str) -> tuple[str, str, list[str]]:
    """Tag the parent run and the winner's child run with the selection; share the UI's view of them.

    ``columns`` are the metrics the MLflow runs table shows, ``order_by`` the metric it sorts by
    (the selection metric): ``mlflow.search_runs`` over the parent's children ordered by it
    gives the selected candidate. Returns (uri, parent run, failed candidates).
    """
    uri, parent = result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"]
    failed = [e["name"] for e in result["candidates"] if e["status"] == "failed"]
    tags = {"rlformulate.selected": str(result["selected"]), "rlformulate.selection_rule": result["selection_rule"]}
    if failed:
        tags["rlformulate.failed_candidates"] = ",".join(failed)
    tracking.set_tags(uri, parent, tags)
    for e in result["candidates"]:
        if e["status"] == "finished" and e.get("mlflow_run_id"):
            tracking.set_tags(uri, e["mlflow_run_id"], {"rlformulate.selected": str(e["name"] == result["selected"]).lower()})
    tracking.share_view(uri, result["mlflow"]["experiment_id"], parent, columns, order_by)
    return uri, parent, failed


def recorded(render, result: dict, width: int = 160) -> Console:
    """A console that has recorded ``render(result, console)`` without showing it (export_text / export_html)."""
    console = Console(record=True, width=width, file=io.StringIO())
    render(result, console)
    return console


def table_note(render, result: dict, text: str | None = None) -> str:
    """The parent run's description (``mlflow.note.content``): the kind's printed table (``text``), as markdown."""
    text = recorded(render, result).export_text() if text is None else text
    return f"**{result['study']}** ({result['kind']}, selection `{result['selection_rule']}`)\n\n```\n" \
           f"{text.rstrip()}\n```\n"


def register_champion(result: dict) -> None:
    """Register the selected candidate's policy as ``<study>-policy@champion``, if it has one.

    A winning random baseline (or a candidate without a saved policy) registers nothing.
    """
    winner = next((e for e in result["candidates"] if e["name"] == result["selected"]), None)
    if winner and winner.get("policy_dir") and (Path(winner["policy_dir"]) / "policy.d3").is_file():
        uri, name = result["mlflow"]["tracking_uri"], f"{result['study']}-policy"
        version = tracking.register_policy(uri, winner["mlflow_run_id"], Path(winner["policy_dir"]), name)
        result["champion"] = {"model": name, "alias": "champion", "version": str(version)}


def close_record(result: dict, out_dir: Path, failed: list[str], note: str | None = None) -> dict:
    """Write ``result.json`` (and log it), describe and end the parent run, mark the execution record complete."""
    uri, parent = result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"]
    if note:
        tracking.set_tags(uri, parent, {"mlflow.note.content": note})
    write_json_atomic(result, execution_dir(out_dir, parent) / "result.json")  # this execution's own
    write_json_atomic(result, out_dir / "result.json")  # the latest
    tracking.log_artifact(uri, parent, str(out_dir / "result.json"))
    tracking.end_run(uri, parent, "FAILED" if failed else "FINISHED")
    update_record(out_dir, parent_run_id=parent, status="incomplete" if failed else "complete")
    return result


def log_training_curves(result: dict, metrics: list[str], out_dir: Path) -> Path | None:
    """Every finished candidate's per-epoch ``metrics``, read back from its MLflow run, on one figure.

    Written as ``<out_dir>/training_curves.png`` and logged to the parent run; reused candidates'
    copies carry their histories, so they are plotted too.
    """
    uri, parent = result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"]
    curves = {e["name"]: tracking.metric_histories(uri, e["mlflow_run_id"], metrics)
              for e in result["candidates"] if e["status"] == "finished" and e.get("mlflow_run_id")}
    if not any(curves.values()):
        return None
    png = plot_training_curves(curves, f"{result['study']}: training curves", out_dir / "training_curves.png")
    tracking.log_artifact(uri, parent, str(png))
    return png


def log_plot(result: dict, png: Path | None) -> None:
    """Log a study-level plot to the parent run (nothing when there is none)."""
    if png is not None:
        tracking.log_artifact(result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"], str(png))
