"""Fan-in of an OPE-quality study: score every estimator against ground truth, record, print the tables.

The first table is the paper's "Off-Policy Evaluation performance on Lunar Lander": one column
per policy; rows are the ground truth ("GT discounted", which is what the estimators estimate,
and "GT undiscounted", the paper's row) and each estimator's value with its bootstrap interval. The
second gives each estimator's quality over the policies (``rlformulate.ope.quality``).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from rich.console import Console
from rich.table import Table

from rlformulate import tracking
from rlformulate.config.ope_quality import OPEQualityStudyConfig
from rlformulate.data import LoggedDataset
from rlformulate.ope.quality import METRICS, estimator_quality
from rlformulate.results import close_record, open_record
from rlformulate.selection import rank, rank_by_ground_truth, selection_rule

TRUTH = "discounted_mean"  # the estimators estimate the discounted return from the initial states


def quality_summary(entries: list[dict], estimators: list[str], relative_error_floor: float = 1.0) -> dict:
    """Per estimator, its quality over the finished policies that have ground truth and its estimate.

    Besides the five metrics: ``n_policies``, ``top_pick``, ``true_best``, and the regret of the
    lower-bound rule (``regret_at_1_lower_bound``: the pick by ``ci_low`` instead of the value).
    """
    out = {}
    for est in estimators:
        done = [e for e in entries if e["status"] == "finished" and e.get("ground_truth") and est in e.get("ope", {})]
        if not done:
            continue
        names = [e["name"] for e in done]
        truth = [e["ground_truth"][TRUTH] for e in done]
        q = estimator_quality([e["ope"][est]["value"] for e in done], truth, names, relative_error_floor).to_dict()
        lower = estimator_quality([e["ope"][est]["ci_low"] for e in done], truth, names, relative_error_floor)
        out[est] = {**q, "regret_at_1_lower_bound": lower.regret_at_1, "top_pick_lower_bound": lower.top_pick}
    return out


def build_quality_result(cfg: OPEQualityStudyConfig, entries: list[dict], dataset: LoggedDataset, mlflow_info: dict,
                         flow_run_id: str | None, state_features: list[str], behavior: dict) -> dict:
    est, rule = cfg.selection.estimator, cfg.selection.rule
    ranking = rank(entries, est, rule)
    gt_ranking = rank_by_ground_truth(entries, TRUTH)
    selected = ranking[0] if ranking else None
    gt_selected = gt_ranking[0] if gt_ranking else None
    return {
        "study": cfg.name, "kind": cfg.kind, "dataset": dataset.summary(), "mlflow": mlflow_info,
        "prefect": {"flow_run_id": flow_run_id}, "gamma": cfg.gamma,
        "state": {"name": cfg.state.name, "features": state_features},
        "estimators": list(cfg.ope.estimators),
        "target_policy": {"epsilon": cfg.ope.epsilon, "clip": cfg.ope.clip,
                          "note": "dm values the greedy policy; the IS family its epsilon-soft version"},
        "behavior": behavior,
        "candidates": entries, "ranking": ranking, "selected": selected, "selection_rule": selection_rule(est, rule),
        "ground_truth_ranking": gt_ranking, "ground_truth_selected": gt_selected,
        "selection_matches_ground_truth": (selected == gt_selected) if gt_selected and selected else None,
        "quality": quality_summary(entries, cfg.ope.estimators, cfg.quality.relative_error_floor),
        "quality_against": f"ground_truth.{TRUTH}",
        "config": cfg.model_dump(mode="json", by_alias=True),
    }


def write_ope_table(result: dict, path: Path) -> Path:
    """The paper's table as CSV: one row per ground truth / estimator, one column per policy."""
    entries = result["candidates"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "quantity"] + [e["name"] for e in entries])
        for key, label in ((TRUTH, "ground truth (discounted)"), ("return_mean", "ground truth (undiscounted)")):
            w.writerow([label, "value"] + [(e.get("ground_truth") or {}).get(key, "") for e in entries])
        for est in result["estimators"]:
            for q in ("value", "ci_low", "ci_high", "ess"):
                w.writerow([est, q] + [(e.get("ope") or {}).get(est, {}).get(q, "") for e in entries])
    return path


def record_quality(result: dict, out_dir: Path) -> dict:
    """Tag the parent run, log the quality metrics and tables, write ``result.json``, close the parent run."""
    uri, parent, failed = open_record(result)
    metrics = {f"quality.{est}.{m}": q[m] for est, q in result["quality"].items()
               for m in (*METRICS, "regret_at_1_lower_bound") if q.get(m) is not None}
    if result["selection_matches_ground_truth"] is not None:
        metrics["selection_matches_ground_truth"] = float(result["selection_matches_ground_truth"])
    tracking.log_metrics(uri, parent, metrics)
    tracking.log_dict(uri, parent, {"quality": result["quality"], "ranking": result["ranking"],
                                    "ground_truth_ranking": result["ground_truth_ranking"]}, "quality.json")
    tracking.log_artifact(uri, parent, str(write_ope_table(result, out_dir / "ope_table.csv")))
    console = Console(record=True, width=200, file=io.StringIO())  # captured for the artifact, not shown
    render_ope_quality(result, console)
    (out_dir / "ope_quality.txt").write_text(console.export_text())
    tracking.log_artifact(uri, parent, str(out_dir / "ope_quality.txt"))
    return close_record(result, out_dir, failed)


def _cell(est: dict | None, status: str) -> str:
    if est is None:
        return "-" if status == "finished" else "failed"
    return f"{est['value']:.2f}\n[{est['ci_low']:.1f}, {est['ci_high']:.1f}]"


def _num(x, fmt: str = "{:.3f}") -> str:
    return "-" if x is None else fmt.format(x)


def render_ope_quality(result: dict, console: Console | None = None) -> None:
    """The paper's table (ground truth and every estimator per policy), then the estimators' quality."""
    console = console or Console()
    entries = result["candidates"]
    conf = round(100 * result.get("config", {}).get("ope", {}).get("bootstrap", {}).get("confidence", 0.95))
    table = Table(title=f"{result['study']}: off-policy evaluation performance "
                        f"(γ={result.get('gamma')}, value [{conf}% CI over episodes])")
    table.add_column("", no_wrap=True)
    for e in entries:
        table.add_column(e["name"] + (" *" if e["name"] == result["selected"] else ""), justify="right")
    gts = [e.get("ground_truth") for e in entries]
    table.add_row("GT discounted", *[_num(g and g[TRUTH], "{:.2f}") for g in gts])
    table.add_row("GT undiscounted (sd)",
                  *[f"{g['return_mean']:.1f} ({g['return_std']:.1f})" if g else "-" for g in gts], end_section=True)
    for est in result["estimators"]:
        label = "dm (FQE)" if est == "dm" else est
        table.add_row(label, *[_cell((e.get("ope") or {}).get(est), e["status"]) for e in entries])
    ess = [next((d["ess"] for d in (e.get("ope") or {}).values() if "ess" in d), None) for e in entries]
    if any(x is not None for x in ess):
        n = result["dataset"]["n_episodes"]
        table.add_row(f"ESS, IS family (n={n})", *[_num(x, "{:.1f}") for x in ess], end_section=True)
    console.print(table)

    q = Table(title=f"estimator quality against the discounted ground truth ({len(entries)} policies)")
    for col in ("estimator", "Spearman", "Kendall", "regret@1", "MAE", "MRE", "top pick", "n"):
        q.add_column(col, justify="left" if col in ("estimator", "top pick") else "right")
    for est, m in result["quality"].items():
        q.add_row("dm (FQE)" if est == "dm" else est, _num(m["spearman"]), _num(m["kendall"]),
                  _num(m["regret_at_1"], "{:.2f}"), _num(m["mean_abs_error"], "{:.2f}"),
                  _num(m["mean_rel_error"], "{:.1%}"), m["top_pick"], str(m["n_policies"]))
    console.print(q)

    b = result.get("behavior") or {}
    if b.get("source") == "model":
        console.print(f"behaviour probabilities: {b['model']} model, held-out log-loss {b['log_loss']:.4f} nats/step "
                      f"({b['held_out_episodes']} held-out episodes)")
    elif b:
        console.print(f"behaviour probabilities: logged ({b.get('column')}); mean -log mu {b['mean_neg_log_prob']:.4f}")
    tp = result.get("target_policy") or {}
    console.print(f"target policies: dm greedy; IS family ε-soft with ε={tp.get('epsilon')}"
                  + (f", weights clipped at {tp['clip']}" if tp.get("clip") else ""))
    for e in entries:
        if e["status"] == "failed":
            console.print(f"[red]{e['name']} failed:[/red] {e['error']}")
        for est, err in (e.get("ope_errors") or {}).items():
            console.print(f"[yellow]{e['name']} {est}:[/yellow] {err}")
    console.print(f"selected: [bold]{result['selected']}[/bold]  ({result['selection_rule']}; ranking "
                  f"{', '.join(result['ranking'])})")
    if result.get("ground_truth_selected"):
        verdict = "matches" if result["selection_matches_ground_truth"] else "does NOT match"
        console.print(f"ground-truth best (discounted return): {result['ground_truth_selected']}; the pick {verdict} it")
