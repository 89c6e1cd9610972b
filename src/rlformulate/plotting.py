"""Plotting primitives: matplotlib on the Agg backend, figure saving, and the plots every study kind shares.

A leaf module: it imports nothing of ours.
"""

from __future__ import annotations

from pathlib import Path

STYLE = {  # one look for every figure of a study
    "figure.dpi": 110, "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8,
    "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False, "axes.spines.right": False,
    "axes.prop_cycle": "cycler('color', ['#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e', '#8c564b', "
                       "'#e377c2', '#7f7f7f', '#17becf'])",
}


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (workers have no display), in ``STYLE``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(STYLE)
    return plt


def confidence_label(result: dict) -> str:
    """The label of an interval, e.g. "95% CI", from the study's configured bootstrap confidence."""
    conf = ((result.get("config") or {}).get("ope") or {}).get("bootstrap", {}).get("confidence", 0.95)
    return f"{100 * conf:g}% CI"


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
    ax.errorbar([x - 0.1 for x in xs], vals, yerr=[lo, hi], fmt="o", capsize=4,
                label=f"OPE {est} ({confidence_label(result)})")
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


def plot_training_curves(curves: dict[str, dict[str, list[tuple[int, float]]]], title: str, path: Path) -> Path:
    """Every candidate's training curves on one figure: one panel per metric, one line per candidate.

    ``curves``: candidate -> metric (e.g. ``cql.loss``, ``fqe.initial_value``) -> [(epoch, value)].
    """
    plt = pyplot()
    metrics = sorted({m for per in curves.values() for m in per})
    fig, axes = plt.subplots(1, max(1, len(metrics)), figsize=(3.6 * max(1, len(metrics)), 3.2), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        for name, per in curves.items():
            if per.get(metric):
                steps, values = zip(*per[metric])
                ax.plot(steps, values, marker=".", label=name)
        ax.set_title(metric)
        ax.set_xlabel("epoch")
    axes[0][0].legend()
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_estimates_vs_truth(result: dict, path: Path, truth: str = "discounted_mean") -> Path:
    """Each estimator's estimate against the ground truth: one marker per estimator, the diagonal y = x."""
    plt = pyplot()
    done = [e for e in result["candidates"] if e["status"] == "finished" and e.get("ground_truth")]
    fig, ax = plt.subplots(figsize=(5.0, 4.4))
    markers = "osD^v<>pP*X"
    values = []
    for i, est in enumerate(result.get("estimators") or []):
        pts = [(e["ground_truth"][truth], e["ope"][est]) for e in done if est in (e.get("ope") or {})]
        if not pts:
            continue
        xs = [x for x, _ in pts]
        ys = [d["value"] for _, d in pts]
        err = [[d["value"] - d["ci_low"] for _, d in pts], [d["ci_high"] - d["value"] for _, d in pts]]
        ax.errorbar(xs, ys, yerr=err, fmt=markers[i % len(markers)], capsize=3, alpha=0.85, label=est)
        values += xs + ys
    if values:
        lo, hi = min(values), max(values)
        ax.plot([lo, hi], [lo, hi], color="0.5", linestyle="--", linewidth=1, label="estimate = truth")
    ax.set_xlabel(f"ground truth ({truth.replace('_', ' ')})")
    ax.set_ylabel(f"estimate ({confidence_label(result)})")
    ax.set_title(result["study"])
    ax.legend()
    return save_figure(fig, path)


def plot_utilization_shares(entries: list[dict], title: str, path: Path) -> Path | None:
    """Each candidate's share of state utilization per modality, as grouped bars (None without SU)."""
    sus = [(e["name"], e["state_utilization"]["groups"]) for e in entries if e.get("state_utilization")]
    if not sus:
        return None
    plt = pyplot()
    groups = sorted({g for _, su in sus for g in su})
    fig, ax = plt.subplots(figsize=(1.6 + 0.9 * len(sus) * max(1, len(groups)) ** 0.5, 3.2))
    width = 0.8 / len(groups)
    for j, g in enumerate(groups):
        ax.bar([i + j * width for i in range(len(sus))], [su.get(g, 0.0) for _, su in sus], width, label=g)
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(sus))], [n for n, _ in sus])
    ax.set_ylabel("share of state utilization")
    ax.set_title(title)
    ax.legend()
    return save_figure(fig, path)
