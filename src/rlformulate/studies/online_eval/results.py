"""Fan-in of an online study: the long-format table, its analysis, the record in MLflow, ``result.json``.

An online study compares agents; it selects nothing: ``ranking`` is empty, ``selected`` null and
``selection_rule`` says so. Its own fields: ``rl`` (the resolved RL policy), ``assignment`` (who
met which agent in which order), ``table`` (where the long-format table is), ``summary`` (mean
and sd by metric x agent x condition) and ``tests`` (the Mann-Whitney U tests).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from rlformulate import tracking
from rlformulate.data.table import LoggedDataset
from rlformulate.files import write_atomic
from rlformulate.runs.fan_in import close_record, open_record, recorded, table_note
from rlformulate.studies.online_eval.analysis import COLUMNS, analyze
from rlformulate.studies.online_eval.config import OnlineEvalConfig
from rlformulate.studies.online_eval.plan import plan_sessions
from rlformulate.studies.online_eval.report import render_online_eval

SELECTION_RULE = "none: an online study compares agents and selects nothing"


def long_table(entries: list[dict]) -> pd.DataFrame:
    """The rows of every finished session: participant, agent, condition, metric, value (NaN where undefined)."""
    rows = [r for e in entries if e["status"] == "finished" for r in e.get("rows", [])]
    frame = pd.DataFrame(rows, columns=list(COLUMNS))
    frame["value"] = pd.to_numeric(frame["value"], errors="coerce").astype(float)  # null -> NaN
    return frame


def build_online_result(cfg: OnlineEvalConfig, entries: list[dict], dataset: LoggedDataset, mlflow_info: dict,
                        prefect_info: dict, policy: dict, out_dir: Path) -> dict:
    """``result.json`` of the study; writes the table (CSV and Parquet) and the analysis into ``out_dir``."""
    planned = {s.name: s for s in plan_sessions(cfg)}
    for e in entries:  # a failed session's entry knows only its name
        s = planned[e["name"]]
        e.setdefault("participant", s.participant)
        e.setdefault("agent", s.agent)
        e.setdefault("order", s.order)
    out_dir = Path(out_dir)
    frame = long_table(entries)
    csv = write_atomic(out_dir / "table.csv", frame.to_csv(index=False))
    parquet = write_atomic(out_dir / "table.parquet", lambda f: frame.to_parquet(f, index=False))
    analysis = analyze(frame, out_dir / "analysis", cfg.name) if not frame.empty else None
    assignment = [{"participant": s.participant, "agent": s.agent, "order": s.order} for s in planned.values()]
    return {
        "study": cfg.name, "kind": cfg.kind, "dataset": dataset.summary(), "mlflow": mlflow_info,
        "prefect": prefect_info, "gamma": cfg.gamma, "rl": policy,
        "assignment": assignment,
        "candidates": [{k: v for k, v in e.items() if k != "rows"} for e in entries],
        "ranking": [], "selected": None, "selection_rule": SELECTION_RULE,
        "table": {"csv": str(csv), "parquet": str(parquet), "rows": len(frame), "columns": list(COLUMNS)},
        "summary": analysis.summary.to_dict("records") if analysis else [],
        "tests": analysis.tests.to_dict("records") if analysis else [],
        "analysis_files": {k: str(v) for k, v in analysis.files.items()} if analysis else {},
        "config": cfg.model_dump(mode="json", by_alias=True),
    }


def record_online_result(result: dict, out_dir: Path) -> dict:
    """Log the table, the analysis and its plots to the parent run, print the tables into its note, close it."""
    metrics = [f"{m}.overall" for m in ("tracking_rmse_px", "sysmon_failure_pct", "resman_failure_pct",
                                        "comms_failure_pct")]
    uri, parent, failed = open_record(result, metrics + ["return"], "return")
    tracking.log_artifact(uri, parent, result["table"]["csv"])
    tracking.log_artifact(uri, parent, result["table"]["parquet"])
    for name, path in result["analysis_files"].items():
        tracking.log_artifact(uri, parent, path, "plots" if name.startswith("plot:") else None)
    tracking.log_dict(uri, parent, {"assignment": result["assignment"], "rl": result["rl"]}, "assignment.json")
    cells = {f"{r['metric']}.{r['agent']}.{r['condition']}": r["mean"] for r in result["summary"]
             if r["mean"] is not None and r["mean"] == r["mean"]}  # the table's cells on the parent run too
    if cells:
        tracking.log_metrics(uri, parent, cells)
    text = recorded(render_online_eval, result).export_text()
    return close_record(result, Path(out_dir), failed, table_note(render_online_eval, result, text))
