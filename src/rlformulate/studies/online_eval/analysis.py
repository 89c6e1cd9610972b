"""Statistics of an online study, on any long-format table: the simulator's, or a real study's logs.

The table has one row per participant x agent x condition x metric, with the columns
``participant``, ``agent``, ``condition``, ``metric`` and ``value`` (CSV or Parquet; any other
column is ignored). A participant with several rows for one cell (e.g. two sessions with the same
agent) contributes their mean. NaN values (nothing to measure, e.g. communications in UL) are left
out of every statistic.

- :func:`summarize`: mean and sample SD (ddof = 1) over participants, by metric x agent x condition,
  as the paper's table "Individual task performance in NASA MATB-II" reports them;
- :func:`mann_whitney`: every pair of agents per metric x condition, two-sided Mann-Whitney U
  (``scipy.stats.mannwhitneyu``, its default method: exact for small samples without ties); U is the
  statistic of the first agent of the pair; stars as in the paper's figures: ``*`` p < 0.05,
  ``**`` p < 0.01, ``***`` p < 0.001, ``ns`` otherwise. The two samples are treated as independent,
  as the paper's tests treat them, although an RB and an RL sample may share participants;
- :func:`plot_metrics`: grouped bars (conditions x agents, SD whiskers) with the stars of the
  significant pairs, one PNG per metric;
- :func:`analyze`: all three, written as ``summary.csv``, ``tests.csv`` and ``plots/<metric>.png``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from rlformulate.config.load import ConfigError
from rlformulate.files import write_atomic
from rlformulate.plotting import pyplot, save_figure

COLUMNS = ("participant", "agent", "condition", "metric", "value")
CONDITION_ORDER = ("UL", "NL", "OL", "overall")
AGENT_ORDER = ("RB", "RL", "RLFT")


def stars(p: float) -> str:
    """The paper's significance marks: *** p < 0.001, ** p < 0.01, * p < 0.05, else ns ('' when p is NaN)."""
    if p is None or not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "ns"


def read_table(path: str | Path) -> pd.DataFrame:
    """A long-format table from CSV or Parquet, checked (:func:`check_table`). Raises ConfigError."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file; give a CSV or Parquet table with columns {list(COLUMNS)}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            frame = pd.read_csv(path)
        elif suffix in (".parquet", ".pq"):
            frame = pd.read_parquet(path)
        else:
            raise ConfigError(f"{path}: unknown table format {suffix!r}; give a .csv or .parquet file")
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - any reader failure is the user's file
        raise ConfigError(f"{path}: cannot be read as {suffix[1:]} ({type(exc).__name__}: {exc})") from None
    return check_table(frame, str(path))


def check_table(frame: pd.DataFrame, where: str = "table") -> pd.DataFrame:
    """The table's five columns, ``value`` as float. Raises ConfigError naming a missing column or a bad row."""
    missing = [c for c in COLUMNS if c not in frame.columns]
    if missing:
        raise ConfigError(f"{where}: column {missing[0]!r} is missing (a long-format table needs the columns "
                          f"{list(COLUMNS)}; it has {list(frame.columns)})")
    out = frame.loc[:, list(COLUMNS)].copy()
    for col in ("participant", "agent", "condition", "metric"):
        empty = out[col].isna().to_numpy()
        if empty.any():
            raise ConfigError(f"{where}: column {col!r} is empty in row {int(np.flatnonzero(empty)[0])}")
        out[col] = out[col].astype(str)
    values = pd.to_numeric(out["value"], errors="coerce")
    bad = (values.isna() & out["value"].notna()).to_numpy()
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise ConfigError(f"{where}: column 'value' is not a number in row {row} ({out['value'].iloc[row]!r})")
    out["value"] = values.astype(float)
    if out.empty:
        raise ConfigError(f"{where}: the table has no rows")
    return out


def in_order(values, preferred) -> list[str]:
    """The distinct ``values``: those in ``preferred`` in its order, then the others as first seen."""
    seen = list(dict.fromkeys(values))
    return [v for v in preferred if v in seen] + [v for v in seen if v not in preferred]


def _per_participant(frame: pd.DataFrame) -> pd.DataFrame:
    """One value per participant x agent x condition x metric (their mean), NaN dropped."""
    frame = frame.dropna(subset=["value"])
    return frame.groupby(["metric", "agent", "condition", "participant"], sort=False)["value"].mean().reset_index()


def summarize(frame: pd.DataFrame) -> pd.DataFrame:
    """Mean and sample SD over participants: columns metric, agent, condition, n, mean, sd (SD NaN when n < 2)."""
    frame = check_table(frame)
    per = _per_participant(frame)
    metrics = list(dict.fromkeys(frame["metric"]))
    agents = in_order(frame["agent"], AGENT_ORDER)
    conditions = in_order(frame["condition"], CONDITION_ORDER)
    rows = []
    for metric, agent, cond in itertools.product(metrics, agents, conditions):
        if not ((frame["metric"] == metric) & (frame["agent"] == agent) & (frame["condition"] == cond)).any():
            continue
        x = per.loc[(per["metric"] == metric) & (per["agent"] == agent) & (per["condition"] == cond), "value"]
        x = x.to_numpy(float)
        rows.append({"metric": metric, "agent": agent, "condition": cond, "n": len(x),
                     "mean": float(x.mean()) if len(x) else np.nan,
                     "sd": float(x.std(ddof=1)) if len(x) > 1 else np.nan})
    return pd.DataFrame(rows, columns=["metric", "agent", "condition", "n", "mean", "sd"])


def mann_whitney(frame: pd.DataFrame) -> pd.DataFrame:
    """Two-sided Mann-Whitney U of every agent pair per metric x condition.

    Columns: metric, condition, agent_a, agent_b, n_a, n_b, U (of agent_a), p, stars. A pair where
    either agent has no value in that cell is left out.
    """
    from scipy.stats import mannwhitneyu

    frame = check_table(frame)
    per = _per_participant(frame)
    metrics = list(dict.fromkeys(frame["metric"]))
    agents = in_order(frame["agent"], AGENT_ORDER)
    conditions = in_order(frame["condition"], CONDITION_ORDER)
    rows = []
    for metric, cond in itertools.product(metrics, conditions):
        cell = per[(per["metric"] == metric) & (per["condition"] == cond)]
        for a, b in itertools.combinations(agents, 2):
            x = cell.loc[cell["agent"] == a, "value"].to_numpy(float)
            y = cell.loc[cell["agent"] == b, "value"].to_numpy(float)
            if not len(x) or not len(y):
                continue
            res = mannwhitneyu(x, y, alternative="two-sided")
            p = float(res.pvalue)
            rows.append({"metric": metric, "condition": cond, "agent_a": a, "agent_b": b, "n_a": len(x),
                         "n_b": len(y), "U": float(res.statistic), "p": p, "stars": stars(p)})
    return pd.DataFrame(rows, columns=["metric", "condition", "agent_a", "agent_b", "n_a", "n_b", "U", "p", "stars"])


def mean_sd(mean: float, sd: float, digits: int = 2) -> str:
    """The paper's cell: ``18.48 (3.79)``; ``-`` with nothing measured; the mean alone when the SD is undefined."""
    if mean is None or not np.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f} ({sd:.{digits}f})" if sd is not None and np.isfinite(sd) else f"{mean:.{digits}f}"


def summary_table(summary: pd.DataFrame) -> pd.DataFrame:
    """Wide form of :func:`summarize`: one row per metric x agent, one ``mean (sd)`` column per condition."""
    if summary.empty:
        return pd.DataFrame(columns=["metric", "agent"])
    conditions = in_order(summary["condition"], CONDITION_ORDER)
    rows = []
    for (metric, agent), g in summary.groupby(["metric", "agent"], sort=False):
        cells = {r.condition: mean_sd(r.mean, r.sd) for r in g.itertuples()}
        rows.append({"metric": metric, "agent": agent, **{c: cells.get(c, "-") for c in conditions}})
    return pd.DataFrame(rows, columns=["metric", "agent", *conditions])


def plot_metric(summary: pd.DataFrame, tests: pd.DataFrame, metric: str, path: Path, title: str = "") -> Path:
    """Grouped bars of one metric: conditions on x, one bar per agent (SD whiskers), stars over significant pairs."""
    plt = pyplot()
    s = summary[summary["metric"] == metric]
    conditions = in_order(s["condition"], CONDITION_ORDER)
    agents = in_order(s["agent"], AGENT_ORDER)
    width = 0.8 / max(1, len(agents))
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(conditions), 3.4))
    top = 0.0
    for j, agent in enumerate(agents):
        cells = {r.condition: r for r in s[s["agent"] == agent].itertuples()}
        means = [getattr(cells.get(c), "mean", np.nan) for c in conditions]
        sds = [getattr(cells.get(c), "sd", np.nan) for c in conditions]
        xs = np.arange(len(conditions)) + (j - (len(agents) - 1) / 2) * width
        ax.bar(xs, means, width, yerr=np.nan_to_num(sds), capsize=3, label=agent)
        top = max(top, np.nanmax(np.array(means, float) + np.nan_to_num(sds), initial=0.0))
    step = 0.08 * (top or 1.0)
    t = tests[(tests["metric"] == metric) & tests["stars"].isin(["*", "**", "***"])] if not tests.empty else tests
    level = dict.fromkeys(conditions, top + step)
    for r in t.itertuples():
        if r.condition not in level:
            continue
        i = conditions.index(r.condition)
        xa = i + (agents.index(r.agent_a) - (len(agents) - 1) / 2) * width
        xb = i + (agents.index(r.agent_b) - (len(agents) - 1) / 2) * width
        y = level[r.condition]
        ax.plot([xa, xa, xb, xb], [y - step / 3, y, y, y - step / 3], color="black", linewidth=0.8)
        ax.text((xa + xb) / 2, y, r.stars, ha="center", va="bottom", fontsize=8)
        level[r.condition] = y + 2 * step  # room for the stars above the bracket
    ax.set_xticks(range(len(conditions)), conditions)
    ax.set_ylabel(metric)
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]), top=max(level.values(), default=top) + step)
    ax.set_title(title or metric)
    ax.legend(loc="upper left", ncols=len(agents))
    return save_figure(fig, Path(path))


@dataclass
class Analysis:
    summary: pd.DataFrame  # metric, agent, condition, n, mean, sd
    tests: pd.DataFrame  # metric, condition, agent_a, agent_b, n_a, n_b, U, p, stars
    files: dict[str, Path] = field(default_factory=dict)  # what was written: summary, tests, plot:<metric>


def plot_metrics(summary: pd.DataFrame, tests: pd.DataFrame, out_dir: Path, title: str = "") -> dict[str, Path]:
    """One grouped bar plot per metric, ``<out_dir>/<metric>.png``."""
    return {m: plot_metric(summary, tests, m, Path(out_dir) / f"{m}.png", f"{title}: {m}" if title else m)
            for m in dict.fromkeys(summary["metric"])}


def analyze(frame: pd.DataFrame, out_dir: Path | None = None, title: str = "") -> Analysis:
    """Summary and tests of a long-format table; with ``out_dir``, also summary.csv, tests.csv and plots/."""
    frame = check_table(frame)
    result = Analysis(summarize(frame), mann_whitney(frame))
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        result.files["summary"] = write_atomic(out / "summary.csv", result.summary.to_csv(index=False))
        result.files["tests"] = write_atomic(out / "tests.csv", result.tests.to_csv(index=False))
        for metric, png in plot_metrics(result.summary, result.tests, out / "plots", title).items():
            result.files[f"plot:{metric}"] = png
    return result
