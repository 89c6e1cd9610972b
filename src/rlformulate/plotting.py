"""Plotting primitives: matplotlib on the Agg backend, figure saving, and the plots every study kind shares.

A leaf module: it imports nothing of ours.
"""

from __future__ import annotations

from pathlib import Path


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
