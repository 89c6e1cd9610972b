"""The OPE-quality study's tables, printed at the end of a run and by ``rlformulate report``.

The first table is the paper's "Off-Policy Evaluation performance on Lunar Lander": one column
per policy; rows are the ground truth ("GT discounted", which is what the estimators estimate,
and "GT undiscounted", the paper's row) and each estimator's value with its bootstrap interval. The
second gives each estimator's quality over the policies (``rlformulate.ope.quality``), with DOPE's
normalized regret@1 and the coverage of its intervals.
"""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from rlformulate.evaluation.selection import verdict_text

TRUTH = "discounted_mean"  # the estimators estimate the discounted return from the initial states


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
    given = any(e.get("given_truth") for e in entries)  # `truth`: values given, not rolled out
    if given:
        table.add_row("truth (given)", *[_num((e.get("given_truth") or {}).get(TRUTH), "{:.2f}") for e in entries],
                      end_section=not any(gts))
    if any(gts) or not given:
        table.add_row("GT discounted", *[_num(g and g[TRUTH], "{:.2f}") for g in gts])
    if any(e.get("ground_truth_soft") for e in entries):  # the truth of the IS family's epsilon-soft targets
        eps = (result.get("target_policy") or {}).get("epsilon")
        table.add_row(f"GT discounted, {eps}-soft", *[_num((e.get("ground_truth_soft") or {}).get(TRUTH), "{:.2f}")
                                                      for e in entries])
    if any(gts) or not given:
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

    against = "the given truth" if given else "the discounted ground truth"
    q = Table(title=f"estimator quality against {against} ({len(entries)} policies)")
    for col in ("estimator", "Spearman", "Kendall", "regret@1", "norm. regret@1", "MAE", "MRE", "CI coverage",
                "top pick", "n"):
        q.add_column(col, justify="left" if col in ("estimator", "top pick") else "right")
    for est, m in result["quality"].items():
        covered = "-" if m.get("coverage") is None else f"{m['n_covered']}/{m['n_policies']}"
        q.add_row("dm (FQE)" if est == "dm" else est, _num(m["spearman"]), _num(m["kendall"]),
                  _num(m["regret_at_1"], "{:.2f}"), _num(m.get("normalized_regret_at_1")),
                  _num(m["mean_abs_error"], "{:.2f}"), _num(m["mean_rel_error"], "{:.1%}"), covered,
                  m["top_pick"], str(m["n_policies"]))
    console.print(q)

    b = result.get("behavior") or {}
    if b.get("source") == "model":
        console.print(f"behaviour probabilities: {b['model']} model cross-fitted over {b.get('folds')} folds of "
                      f"episodes, out-of-fold log-loss {b['log_loss']:.4f} nats/step, calibration error "
                      f"{b.get('calibration_ece') or float('nan'):.3f}")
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
        best = "given truth's best" if given else "ground-truth best (discounted return)"
        console.print(f"{best}: {result['ground_truth_selected']}; {verdict_text(result)}")
