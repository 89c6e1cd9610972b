"""The reward study's table (the paper's "Reward function selection via DM-FQE") and its separation plot."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table

from rlformulate.plotting import confidence_label, pyplot, save_figure
from rlformulate.studies.reward.config import SeparationConfig
from rlformulate.studies.reward.separation import (
    Separation,
    histogram_distributions,
    pooled_standardize,
)


def plot_separation(good, bad, sep: Separation, cfg: SeparationConfig, title: str, path: Path) -> Path:
    """The two pooled-standardized value distributions on shared bins, with their means."""
    plt = pyplot()

    zg, zb, _, _ = pooled_standardize(good, bad)
    edges = histogram_distributions(zg, zb, cfg.n_bins, cfg.smoothing)[2]
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for z, label, mean, color in ((zg, "good (π+)", sep.mean_good, "tab:green"),
                                  (zb, "bad (π−)", sep.mean_bad, "tab:red")):
        ax.hist(z, bins=edges, density=True, alpha=0.45, color=color, label=f"{label}, mean {mean:.2f}")
        ax.axvline(mean, color=color, linestyle="--")
    ax.set_xlabel("FQE value of the initial states (standardized together)")
    ax.set_ylabel("density")
    ax.set_title(f"{title}\nΔ={sep.mean_difference:.3f}, JS={sep.js:.3g}, KL={sep.kl:.3g}", fontsize=9)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


_ROWS = [  # (label, separation key, format)
    ("mean worst (π−)", "mean_bad", "{:.3f}"),
    ("mean best (π+)", "mean_good", "{:.3f}"),
    ("mean difference", "mean_difference", "{:.3f}"),
    ("  {ci}", None, None),  # the configured confidence level
    ("JS divergence", "js", "{:.3g}"),
    ("KL divergence", "kl", "{:.3g}"),
    ("Cohen's d", "cohens_d", "{:.3f}"),
]


def policy_order_warning(policies: dict) -> str | None:
    """Say so when the ground truth has the "good" policy no better than the "bad" one.

    The separation measures assume pi+ is truly better than pi-; when rollouts say otherwise,
    a reward that separates them well says nothing about the reward's quality.
    """
    good, bad = ((policies.get(role) or {}).get("ground_truth") for role in ("good", "bad"))
    if not good or not bad or good["return_mean"] > bad["return_mean"]:
        return None
    return (f"by ground truth the good policy ({good['return_mean']:.1f}) is not better than the bad one "
            f"({bad['return_mean']:.1f}); the separation ranks rewards by how they tell these two apart, "
            "not by reward quality — choose policies whose order is known")


def render_reward(result: dict, console: Console | None = None) -> None:
    """The paper's table "Reward function selection via DM-FQE": one column per reward function."""
    console = console or Console()
    entries = result["candidates"]
    table = Table(title=f"{result['study']}  (reward, selection {result['selection_rule']})")
    table.add_column("")
    for e in entries:
        table.add_column(e["name"] + (" *" if e["name"] == result["selected"] else ""), justify="right")
    for label, key, fmt in _ROWS:
        cells = []
        for e in entries:
            sep = e.get("separation")
            if not sep:
                cells.append("-" if e["status"] == "finished" else "failed")
            elif key is None:
                cells.append(f"[{sep['mean_difference_ci_low']:.2f}, {sep['mean_difference_ci_high']:.2f}]")
            else:
                cells.append("undefined" if sep[key] is None else fmt.format(sep[key]))
        table.add_row(label.format(ci=confidence_label(result)), *cells)
    ope_row = lambda role: [f"{e['ope'][f'fqe_{role}']['value']:.2f}" if e.get("ope") else "-" for e in entries]  # noqa: E731
    table.add_row("FQE value π− (raw)", *ope_row("bad"))
    table.add_row("FQE value π+ (raw)", *ope_row("good"))
    if result.get("validation"):
        table.add_row("validation: true return (sd)", *[
            f"{e['ground_truth']['return_mean']:.1f} ({e['ground_truth']['return_std']:.1f})"
            if e.get("ground_truth") else "-" for e in entries])
    console.print(table)
    for role in ("good", "bad"):
        p = (result.get("policies") or {}).get(role)
        if p:
            gt = p.get("ground_truth")
            truth = f", true return {gt['return_mean']:.1f} (sd {gt['return_std']:.1f})" if gt else ""
            console.print(f"{role} policy: {p['handle']['reference']}{truth}")
    warning = policy_order_warning(result.get("policies") or {})
    if warning:
        console.print(f"[yellow]warning:[/yellow] {warning}")
    for e in entries:
        if e["status"] == "failed":
            console.print(f"[red]{e['name']} failed:[/red] {e['error']}")
    console.print(f"selected: [bold]{result['selected']}[/bold]  ({result['selection_rule']}; "
                  f"ranking {', '.join(result['ranking'])})")
    val = result.get("validation")
    if val and val.get("best"):
        verdict = "also yields" if val["selected_yields_best_policy"] else "does NOT yield"
        console.print(f"validation: the best policy by true return was trained with {val['best']}; "
                      f"the most separating reward {verdict} the best policy")
