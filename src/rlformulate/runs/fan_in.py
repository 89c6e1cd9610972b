"""Fan-in shared by every study kind: tag the parent run, register the champion, write ``result.json``.

Each kind builds its own result (``rlformulate.studies.<kind>.results``) and records it through these.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

from rich.console import Console

from rlformulate import tracking
from rlformulate.files import write_json_atomic
from rlformulate.plotting import plot_training_curves
from rlformulate.runs.record import execution_dir, update_record

LOG = logging.getLogger("rlformulate")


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


def _has_policy(entry: dict) -> bool:
    return entry.get("status") == "finished" and bool(entry.get("policy_dir")) \
        and (Path(entry["policy_dir"]) / "policy.d3").is_file()


def register_champion(result: dict) -> None:
    """Register the best trained candidate's policy as a new version of ``<study>-policy``.

    Its alias ``best-trained`` names the trained candidate ranked highest (the selection, else the
    first trained candidate of ``ranking``); ``champion`` names the same version when it is the
    selection. A winning random baseline gets no champion (an older execution's is removed, so
    ``@champion`` is never a policy the latest selection beat), while ``@best-trained`` still names
    the trained agent to deploy or fine-tune. Adds ``result["best_trained"]`` and ``result["champion"]``.
    """
    by = {e["name"]: e for e in result["candidates"]}
    order = [result.get("selected")] + list(result.get("ranking") or [])
    best = next((by[n] for n in order if n in by and _has_policy(by[n])), None)
    uri, name = result["mlflow"]["tracking_uri"], f"{result['study']}-policy"
    if best is not None:
        won = best["name"] == result["selected"]
        aliases = ("best-trained", "champion") if won else ("best-trained",)
        version = str(tracking.register_policy(uri, best["mlflow_run_id"], Path(best["policy_dir"]), name, aliases))
        result["best_trained"] = {"model": name, "alias": "best-trained", "version": version, "candidate": best["name"]}
        if won:
            result["champion"] = {"model": name, "alias": "champion", "version": version}
            return
    selected = by.get(result.get("selected"))
    if selected and selected["status"] == "finished" and tracking.drop_alias(uri, name, "champion"):
        LOG.info("%s@champion removed: %s, a baseline, won this execution", name, selected["name"])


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
