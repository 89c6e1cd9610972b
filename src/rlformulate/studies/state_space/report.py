"""The ranked table of a state-space study, printed at the end of a run and by ``rlformulate report``."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from rlformulate.evaluation.selection import p_best_text, verdict_text
from rlformulate.plotting import confidence_label


def _fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def render_state_space(result: dict, console: Console | None = None) -> None:
    """The paper's table "State space selection via DM-FQE" with ground truth, then state utilization."""
    console = console or Console()
    est = result["selection_rule"].split(":", 1)[-1]
    table = Table(title=f"{result['study']}  ({result['kind']}, selection {result['selection_rule']})")
    table.add_column("rank", justify="right")
    table.add_column("candidate")
    table.add_column("status")
    table.add_column(f"OPE {est} [{confidence_label(result)}]", justify="right")
    with_p_best = any("p_best" in (e.get("ope") or {}).get(est, {}) for e in result["candidates"])
    if with_p_best:  # absent from a result.json written before P(best)
        table.add_column("P(best)", justify="right")
    table.add_column("GT discounted (se)", justify="right")
    table.add_column("GT return mean (sd)", justify="right")
    table.add_column("ties with the top", justify="left")
    order = {n: i + 1 for i, n in enumerate(result["ranking"])}
    ope_ties = set(result.get("ope_ties") or [])
    gt_ties = set((result.get("verdict") or {}).get("ground_truth_ties") or [])
    rows = sorted(result["candidates"], key=lambda e: order.get(e["name"], 10**6))
    for e in rows:
        ope = e.get("ope", {}).get(est)
        gt = e.get("ground_truth")
        p_best = [_fmt((ope or {}).get("p_best"), 2)] if with_p_best else []
        table.add_row(
            str(order.get(e["name"], "-")),
            e["name"] + (" *" if e["name"] == result["selected"] else ""),
            e["status"] + (" (reused)" if e.get("reused") else ""),
            f"{ope['value']:.2f} [{ope['ci_low']:.2f}, {ope['ci_high']:.2f}]" if ope else "-",
            *p_best,
            (_fmt(gt["discounted_mean"], 2) + (f" ({gt['discounted_se']:.2f})" if "discounted_se" in gt else ""))
            if gt else "-",
            f"{gt['return_mean']:.1f} ({gt['return_std']:.1f})" if gt else "-",
            ", ".join(w for w, ties in (("OPE", ope_ties), ("GT", gt_ties)) if e["name"] in ties and len(ties) > 1),
        )
    console.print(table)
    said = ([f"OPE cannot tell {sorted(ope_ties)} apart (their {confidence_label(result)}s overlap the top's)"]
            if len(ope_ties) > 1 else []) + ([f"the ground truth cannot tell {sorted(gt_ties)} apart"]
                                             if len(gt_ties) > 1 else [])
    if said:
        console.print("ties: " + "; ".join(said))
    for e in rows:
        conv = e.get("fqe_convergence") or {}
        if conv.get("converged") is False:
            console.print(f"[yellow]{e['name']}: FQE has not converged[/yellow] (mean V(s0) moved "
                          f"{100 * conv['drift']:.0f}% over its last {conv['window']} epochs; tolerance "
                          f"{100 * conv['tolerance']:.0f}%)")
    _render_utilization(rows, console)
    _render_search(result, console)
    for e in rows:
        if e["status"] == "failed":
            console.print(f"[red]{e['name']} failed:[/red] {e['error']}")
    gt_pick = result.get("ground_truth_selected")
    chance = p_best_text(result) if gt_pick is None else ""  # with a ground truth, the verdict line says it
    console.print(f"selected: [bold]{result['selected']}[/bold]" + (f"; {chance}" if chance else ""))
    if with_p_best and result.get("p_best_replicates"):
        console.print(f"P(best): share of {result['p_best_replicates']} paired bootstrap replicates of {est} "
                      "(same resample for every candidate) in which the candidate is highest")
    best = result.get("best_trained")
    if best and result.get("champion"):
        console.print(f"registered: models:/{best['model']}@champion (also @best-trained), version {best['version']}")
    elif best:
        console.print(f"registered: models:/{best['model']}@best-trained = {best['candidate']}, version "
                      f"{best['version']} (no @champion: {result['selected']} has no policy)")
    if gt_pick is not None:
        console.print(f"ground-truth best (discounted return): {gt_pick}; {verdict_text(result)}")


def _render_utilization(rows: list[dict], console: Console) -> None:
    """The paper's SU table: each agent's share of state utilization per modality ('-' if absent)."""
    sus = [(e["name"], e["state_utilization"]["groups"]) for e in rows if e.get("state_utilization")]
    groups = sorted({g for _, su in sus for g in su})
    if len(groups) < 2:
        return
    table = Table(title="state utilization by modality (Singh et al. 2024)")
    table.add_column("candidate")
    for g in groups:
        table.add_column(g, justify="right")
    for name, su in sus:
        table.add_row(name, *[("undefined" if su[g] is None or su[g] != su[g] else f"{su[g]:.1%}")
                              if g in su else "-" for g in groups])  # undefined: the agent uses no feature
    console.print(table)


def search_budget_text(search: dict) -> str:
    """One line: the steps a search spent against an exhaustive search's."""
    b = search["budget"]
    return (f"budget: {b['steps']:,} steps (CQL {b['cql_steps']:,}, FQE {b['fqe_steps']:,}) of an exhaustive "
            f"search's {b['exhaustive_steps']:,} ({100 * b['fraction']:.0f}%)")


def _render_search(result: dict, console: Console) -> None:
    """The rungs of a search (``search:`` successive_halving or hyperband): each candidate's score per rung."""
    search = result.get("search")
    if not search:
        return
    rungs = search["rungs"]
    table = Table(title=f"search: {search['strategy']} (reduction factor {search['reduction_factor']}), "
                        f"FQE score after each rung")
    table.add_column("candidate")
    for k, steps in enumerate(rungs):
        table.add_column(f"rung {k} ({steps:,} steps)", justify="right")
    table.add_column("outcome")
    by_best = sorted(search["candidates"].items(), key=lambda kv: (-len(kv[1]["rungs"]),
                                                                   -(kv[1]["rungs"] or [{"score": 0}])[-1]["score"]))
    for name, c in by_best:
        scores = {r["rung"]: r["score"] for r in c["rungs"]}
        outcome = (f"pruned after rung {c['pruned_at_rung']}" if c["state"] == "pruned"
                   else "through every rung" if c["state"] == "complete" else "not finished")
        table.add_row(name, *[_fmt(scores.get(k), 3) for k in range(len(rungs))], outcome)
    console.print(table)
    console.print(search_budget_text(search))
