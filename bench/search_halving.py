"""Successive halving against the exhaustive search, on the same data and seed: the table of issue 35's acceptance.

For each seed it runs the command line twice on the same config (default the 31-candidate
``configs/lunarlander/state_space.search.yaml``): once with ``search.strategy=exhaustive`` (every
candidate trains ``max_steps`` and is scored once) and once with the config's own strategy. Both
runs share the collected dataset (same ``dataset.collect``) and have their own study names, so
nothing is reused between them. Per seed it prints: the exhaustive search's truth-best candidate
(by the discounted return of its greedy rollouts) and its truth, halving's pick and its truth (its
own rollouts: same ground-truth seed, same episodes), whether that is within noise of the best
(difference within 2 standard errors of the difference), the training + FQE steps each spent, and
the wall time of each ``rlformulate run``. Then one JSON line.

Acceptance (issue 35): halving's pick within noise of the truth-best at every seed; at most 35% of
the exhaustive search's steps and 40% of its wall time on 2 cores.

    python bench/search_halving.py [--config ...] [--seeds 0 1 2] [--set key=value ...] [--out DIR]

A tiny smoke run (minutes, says nothing about the acceptance):

    python bench/search_halving.py --seeds 0 --set train.n_steps=900 --set train.n_steps_per_epoch=100 \\
        --set search.min_steps=100 --set search.max_steps=900 --set ope.fqe.n_steps=300 \\
        --set ope.fqe.n_steps_per_epoch=100 --set ground_truth.episodes=6 --set ground_truth.n_envs=6
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "configs/lunarlander/state_space.search.yaml"


def cli_run(config: Path, out: Path, name: str, sets: list[str]) -> tuple[float, dict]:
    args = [sys.executable, "-m", "rlformulate.cli", "run", str(config), "--output-dir", str(out), "--set", f"name={name}"]
    for s in sets:
        args += ["--set", s]
    started = time.perf_counter()
    proc = subprocess.run(args, cwd=out.parent, capture_output=True, text=True,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        sys.exit(f"rlformulate run {name} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return wall, json.loads((out / name / "result.json").read_text())


def exhaustive_steps(result: dict) -> tuple[int, int]:
    """(CQL, FQE) steps the exhaustive run spent: every trained candidate train.n_steps, FQE once each."""
    cfg = result["config"]
    trained = sum(1 for c in cfg["candidates"] if c.get("policy", "cql") == "cql")
    fqe = cfg["ope"]["fqe"]
    return trained * cfg["train"]["n_steps"], len(cfg["candidates"]) * fqe["n_steps"] * fqe["ensemble"]


def truth(result: dict, name: str | None) -> tuple[float | None, float | None]:
    """(discounted mean, its standard error) of a candidate's rollouts in ``result``."""
    entry = next((e for e in result["candidates"] if e["name"] == name), None)
    gt = (entry or {}).get("ground_truth") or {}
    return gt.get("discounted_mean"), gt.get("discounted_se")


def seed_row(config: Path, out: Path, seed: int, sets: list[str]) -> dict:
    base = [f"seed={seed}", "runtime.show_progress=false", *sets]
    ex_wall, ex = cli_run(config, out, f"exhaustive-s{seed}", base + ["search.strategy=exhaustive"])
    sh_wall, sh = cli_run(config, out, f"halving-s{seed}", base)
    best = ex["ground_truth_selected"]
    best_v, best_se = truth(ex, best)
    pick_v, pick_se = truth(sh, sh["selected"])
    within = None
    if None not in (best_v, pick_v, best_se, pick_se):
        within = best_v - pick_v <= 2 * math.hypot(best_se, pick_se)
    ex_cql, ex_fqe = exhaustive_steps(ex)
    budget = sh["search"]["budget"]
    return {
        "seed": seed, "candidates": len(ex["candidates"]), "truth_best": best, "truth_best_value": best_v,
        "exhaustive_pick": ex["selected"], "exhaustive_pick_value": truth(ex, ex["selected"])[0],
        "halving_pick": sh["selected"], "halving_pick_value": pick_v, "within_noise": within,
        "exhaustive_steps": ex_cql + ex_fqe, "halving_steps": budget["steps"],
        "steps_fraction": round(budget["steps"] / (ex_cql + ex_fqe), 3),
        "exhaustive_wall_s": round(ex_wall, 1), "halving_wall_s": round(sh_wall, 1),
        "wall_fraction": round(sh_wall / ex_wall, 3),
        "survivors": [n for n, c in sh["search"]["candidates"].items() if c["state"] == "complete"],
    }


def _fmt(v, digits=1):
    return "-" if v is None else f"{v:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=DEFAULT)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--set", dest="sets", action="append", default=[], help="a config override, as rlformulate run")
    ap.add_argument("--out", type=Path, default=None, help="output directory (default: a temporary one)")
    args = ap.parse_args()
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="search-halving-")
    out = (args.out or Path(tmp.name) / "outputs").resolve()
    out.mkdir(parents=True, exist_ok=True)
    rows = [seed_row(args.config.resolve(), out, s, args.sets) for s in args.seeds]
    head = ("seed", "truth-best (GT)", "exhaustive pick (GT)", "halving pick (GT)", "within noise",
            "steps: exh / halving (share)", "wall s: exh / halving (share)")
    print(" | ".join(head))
    for r in rows:
        print(" | ".join([
            str(r["seed"]), f"{r['truth_best']} ({_fmt(r['truth_best_value'])})",
            f"{r['exhaustive_pick']} ({_fmt(r['exhaustive_pick_value'])})",
            f"{r['halving_pick']} ({_fmt(r['halving_pick_value'])})", str(r["within_noise"]),
            f"{r['exhaustive_steps']:,} / {r['halving_steps']:,} ({100 * r['steps_fraction']:.0f}%)",
            f"{r['exhaustive_wall_s']} / {r['halving_wall_s']} ({100 * r['wall_fraction']:.0f}%)",
        ]))
    print(json.dumps({"config": str(args.config), "sets": args.sets, "rows": rows}))
    if tmp:
        tmp.cleanup()


if __name__ == "__main__":
    main()
