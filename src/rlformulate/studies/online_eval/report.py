"""The printed tables of an online study: mean (sd) by agent x condition, then the Mann-Whitney U tests.

Used at the end of a run, by ``rlformulate report`` (from ``result.json``) and by
``rlformulate analyze`` (from any long-format table).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
from rich.console import Console
from rich.table import Table

from rlformulate.studies.online_eval.analysis import (
    CONDITION_ORDER,
    analyze,
    in_order,
    read_table,
    summary_table,
)


def render_summary(summary: pd.DataFrame, console: Console, title: str = "") -> None:
    """The paper's table: one row per metric x agent, ``mean (sd)`` per condition (UL, NL, OL, overall)."""
    wide = summary_table(summary)
    table = Table(title=title or "mean (sd) over participants, by agent and condition")
    table.add_column("metric")
    table.add_column("agent")
    conditions = [c for c in wide.columns if c not in ("metric", "agent")]
    for c in conditions:
        table.add_column(c, justify="right")
    n = {(r.metric, r.agent): int(r.n) for r in summary.itertuples() if r.condition == "overall"}
    previous = None
    for r in wide.itertuples(index=False):
        row = r._asdict()
        agent = row["agent"] + (f" (n={n[(row['metric'], row['agent'])]})" if (row["metric"], row["agent"]) in n else "")
        table.add_row(row["metric"] if row["metric"] != previous else "", agent, *[row[c] for c in conditions],
                      end_section=False)
        previous = row["metric"]
    console.print(table)


def render_tests(tests: pd.DataFrame, console: Console, title: str = "") -> None:
    """The U tests: one row per metric x agent pair, ``U, p stars`` per condition."""
    table = Table(title=title or "two-sided Mann-Whitney U (U of the first agent; * p<0.05, ** p<0.01, *** p<0.001)")
    table.add_column("metric")
    table.add_column("pair")
    if tests.empty:
        console.print(table)
        console.print("no pair of agents has values in a common cell")
        return
    conditions = in_order(tests["condition"], CONDITION_ORDER)
    for c in conditions:
        table.add_column(c, justify="right")
    previous = None
    for (metric, a, b), g in tests.groupby(["metric", "agent_a", "agent_b"], sort=False):
        cells = {r.condition: f"U={r.U:g} p={r.p:.3g} {r.stars}" for r in g.itertuples()}
        table.add_row(metric if metric != previous else "", f"{a} vs {b}", *[cells.get(c, "-") for c in conditions])
        previous = metric
    console.print(table)


def render_online_eval(result: dict, console: Console | None = None) -> None:
    """An online study's ``result.json``: sessions, the mean (sd) table and the U tests."""
    console = console or Console()
    sessions = result["candidates"]
    done = [e for e in sessions if e["status"] == "finished"]
    agents = {}
    for e in done:
        agents[e.get("agent", "?")] = agents.get(e.get("agent", "?"), 0) + 1
    console.print(f"[bold]{result['study']}[/bold] (online_eval): {len(done)} of {len(sessions)} sessions finished "
                  f"({', '.join(f'{a} {n}' for a, n in sorted(agents.items()))}); RL agent "
                  f"{(result.get('rl') or {}).get('reference', '-')}")
    summary = pd.DataFrame(result.get("summary") or [], columns=["metric", "agent", "condition", "n", "mean", "sd"])
    summary[["mean", "sd"]] = summary[["mean", "sd"]].astype(float)  # null (NaN in result.json) -> NaN
    tests = pd.DataFrame(result.get("tests") or [],
                         columns=["metric", "condition", "agent_a", "agent_b", "n_a", "n_b", "U", "p", "stars"])
    render_summary(summary, console, f"{result['study']}: mean (sd) over participants")
    render_tests(tests, console)
    for e in sessions:
        if e["status"] == "failed":
            console.print(f"[red]{e['name']} failed:[/red] {e['error']}")
    table = result.get("table") or {}
    if table.get("csv"):
        console.print(f"long-format table: {table['csv']} (rlformulate analyze {table['csv']})")


def analyze_file(path: Path, out_dir: Path | None = None, console: Console | None = None):
    """``rlformulate analyze``: read a long-format table (CSV or Parquet), print its two tables, write the files.

    Raises ConfigError naming a missing column or a bad row. Returns the ``Analysis``.
    """
    console = console or Console(width=None if sys.stdout.isatty() else 160)
    result = analyze(read_table(path), out_dir, Path(path).stem)
    render_summary(result.summary, console, f"{path}: mean (sd) over participants")
    render_tests(result.tests, console)
    if out_dir is not None:
        console.print(f"written: {', '.join(str(p) for k, p in result.files.items() if not k.startswith('plot:'))} "
                      f"and {sum(k.startswith('plot:') for k in result.files)} plots in {Path(out_dir) / 'plots'}")
    return result
