"""Fan-in shared by every study kind: tag the parent run, register the champion, write ``result.json``.

Each kind builds its own result (``rlformulate.studies.<kind>.results``) and records it through these.
"""

from __future__ import annotations

from pathlib import Path

from rlformulate import tracking
from rlformulate.records import update_record, write_json_atomic


def open_record(result: dict) -> tuple[str, str, list[str]]:
    """Tag the parent run with the selection (and any failed candidates); returns (uri, parent run, failed)."""
    uri, parent = result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"]
    failed = [e["name"] for e in result["candidates"] if e["status"] == "failed"]
    tags = {"rlformulate.selected": str(result["selected"]), "rlformulate.selection_rule": result["selection_rule"]}
    if failed:
        tags["rlformulate.failed_candidates"] = ",".join(failed)
    tracking.set_tags(uri, parent, tags)
    return uri, parent, failed


def register_champion(result: dict) -> None:
    """Register the selected candidate's policy as ``<study>-policy@champion``, if it has one.

    A winning random baseline (or a candidate without a saved policy) registers nothing.
    """
    winner = next((e for e in result["candidates"] if e["name"] == result["selected"]), None)
    if winner and winner.get("policy_dir") and (Path(winner["policy_dir"]) / "policy.d3").is_file():
        uri, name = result["mlflow"]["tracking_uri"], f"{result['study']}-policy"
        version = tracking.register_policy(uri, winner["mlflow_run_id"], Path(winner["policy_dir"]), name)
        result["champion"] = {"model": name, "alias": "champion", "version": str(version)}


def close_record(result: dict, out_dir: Path, failed: list[str]) -> dict:
    """Write ``result.json`` (and log it), end the parent run, mark the execution record complete."""
    uri, parent = result["mlflow"]["tracking_uri"], result["mlflow"]["parent_run_id"]
    write_json_atomic(result, out_dir / "result.json")
    tracking.log_artifact(uri, parent, str(out_dir / "result.json"))
    tracking.end_run(uri, parent, "FAILED" if failed else "FINISHED")
    update_record(out_dir, status="incomplete" if failed else "complete")
    return result
