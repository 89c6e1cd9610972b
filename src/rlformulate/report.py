"""The ranked table printed at the end of a study and by ``rlformulate report``; the summary plot."""

from __future__ import annotations

import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table


def _fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def render(result: dict, console: Console | None = None) -> None:
    # a pipe or a CI log gets a wide table instead of rich's 80 columns
    console = console or Console(width=None if sys.stdout.isatty() else 140)
    if result["kind"] == "reward":
        from rlformulate.reward_results import render_reward

        return render_reward(result, console)
    if result["kind"] == "ope_quality":
        from rlformulate.quality_results import render_ope_quality

        return render_ope_quality(result, console)
    est = result["selection_rule"].split(":", 1)[-1]
    table = Table(title=f"{result['study']}  ({result['kind']}, selection {result['selection_rule']})")
    table.add_column("rank", justify="right")
    table.add_column("candidate")
    table.add_column("status")
    table.add_column(f"OPE {est} [95% CI]", justify="right")
    table.add_column("GT discounted", justify="right")
    table.add_column("GT return mean (sd)", justify="right")
    order = {n: i + 1 for i, n in enumerate(result["ranking"])}
    rows = sorted(result["candidates"], key=lambda e: order.get(e["name"], 10**6))
    for e in rows:
        ope = e.get("ope", {}).get(est)
        gt = e.get("ground_truth")
        table.add_row(
            str(order.get(e["name"], "-")),
            e["name"] + (" *" if e["name"] == result["selected"] else ""),
            e["status"] + (" (reused)" if e.get("reused") else ""),
            f"{ope['value']:.2f} [{ope['ci_low']:.2f}, {ope['ci_high']:.2f}]" if ope else "-",
            _fmt(gt["discounted_mean"], 2) if gt else "-",
            f"{gt['return_mean']:.1f} ({gt['return_std']:.1f})" if gt else "-",
        )
    console.print(table)
    _render_utilization(rows, console)
    for e in rows:
        if e["status"] == "failed":
            console.print(f"[red]{e['name']} failed:[/red] {e['error']}")
    console.print(f"selected: [bold]{result['selected']}[/bold]")
    gt_pick = result.get("ground_truth_selected")
    if gt_pick is not None:
        verdict = "matches" if result.get("selection_matches_ground_truth") else "does NOT match"
        console.print(f"ground-truth best (discounted return): {gt_pick}; the OPE pick {verdict} it")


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
        table.add_row(name, *[f"{su[g]:.1%}" if g in su else "-" for g in groups])
    console.print(table)


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (workers have no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> Path:
    """Lay out, write (PNG, 110 dpi, parent directories created) and close ``fig``."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def plot_estimates(result: dict, path: Path) -> Path:
    """OPE estimate with its interval next to the discounted ground truth, per candidate."""
    plt = pyplot()

    est = result["selection_rule"].split(":", 1)[-1]
    done = [e for e in result["candidates"] if e["status"] == "finished"]
    fig, ax = plt.subplots(figsize=(1.8 + 1.4 * max(1, len(done)), 3.6))
    xs = range(len(done))
    vals = [e["ope"][est]["value"] for e in done]
    lo = [e["ope"][est]["value"] - e["ope"][est]["ci_low"] for e in done]
    hi = [e["ope"][est]["ci_high"] - e["ope"][est]["value"] for e in done]
    ax.errorbar([x - 0.1 for x in xs], vals, yerr=[lo, hi], fmt="o", capsize=4, label=f"OPE {est} (95% CI)")
    gts = [e["ground_truth"]["discounted_mean"] if e.get("ground_truth") else float("nan") for e in done]
    ax.plot([x + 0.1 for x in xs], gts, "s", label="ground truth (discounted)")
    ax.set_xticks(list(xs), [e["name"] for e in done])
    ax.set_ylabel("discounted return")
    ax.set_title(result["study"])
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_utilization(su: dict, title: str):
    """Bar chart of per-feature state utilization, coloured by modality. Returns the figure."""
    plt = pyplot()

    feats = list(su["features"])
    fig, ax = plt.subplots(figsize=(max(4.0, 0.25 * len(feats) + 2), 3.2))
    ax.bar(range(len(feats)), [su["features"][f] for f in feats])
    ax.set_xticks(range(len(feats)), feats, rotation=90, fontsize=6)
    shares = ", ".join(f"{g} {v:.0%}" for g, v in su["groups"].items())
    ax.set_title(f"{title}: state utilization ({shares})", fontsize=8)
    ax.set_ylabel("SU")
    fig.tight_layout()
    return fig
