"""The quick Lunar Lander study over several seeds: is the pick right, is S_less last, do the intervals cover?

Runs ``rlformulate run configs/lunarlander/state_space.quick.yaml`` once per seed (the study's
``seed`` and ``dataset.collect.seed`` both set to it, so every seed has its own data, training and
FQE), each in its own output directory, then summarizes the ``result.json`` files: the pick, the
ground truth's best, the verdict with the regret's interval, where S_less ranks, and how often the
FQE interval holds the discounted ground truth. Prints a markdown table and one JSON line.

    python bench/quick_seeds.py [--seeds 0-4] [--out outputs/quick-seeds] [--set KEY=VALUE ...] [--summarize-only]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/lunarlander/state_space.quick.yaml"


def seed_range(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def run_seed(seed: int, out: Path, overrides: list[str]) -> float:
    sets = [f"seed={seed}", f"dataset.collect.seed={seed}", *overrides]
    cmd = [str(Path(sys.executable).parent / "rlformulate"), "run", str(CONFIG), "--output-dir", str(out)]
    cmd += [a for s in sets for a in ("--set", s)]
    started = time.perf_counter()
    with open(out.with_suffix(".log"), "w") as log:
        subprocess.run(cmd, check=True, stdout=log, stderr=subprocess.STDOUT)
    return time.perf_counter() - started


def summarize(result: dict) -> dict:
    cands = {c["name"]: c for c in result["candidates"] if c["status"] == "finished"}
    covered = {n: c["ope"]["fqe"]["ci_low"] <= c["ground_truth"]["discounted_mean"] <= c["ope"]["fqe"]["ci_high"]
               for n, c in cands.items()}
    bias = {n: c["ope"]["fqe"]["value"] - c["ground_truth"]["discounted_mean"] for n, c in cands.items()}
    v = result["verdict"]
    return {"pick": result["selected"], "truth_best": v["best"], "verdict": v["verdict"], "regret": v["regret"],
            "ground_truth_ties": v["ground_truth_ties"], "ope_ranking": result["ranking"],
            "truth_ranking": result["ground_truth_ranking"], "covered": covered, "bias": bias,
            "truth": {n: (c["ground_truth"]["discounted_mean"], c["ground_truth"]["discounted_se"])
                      for n, c in cands.items()}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=seed_range, default=seed_range("0-4"), help="e.g. 0-4")
    p.add_argument("--out", type=Path, default=ROOT / "outputs/quick-seeds")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--summarize-only", action="store_true", help="read the result.json files already there")
    args = p.parse_args()
    rows, walls = {}, {}
    for seed in args.seeds:
        out = args.out / f"seed{seed}"
        if not args.summarize_only:
            out.mkdir(parents=True, exist_ok=True)
            walls[seed] = round(run_seed(seed, out, args.overrides), 1)
            print(f"seed {seed}: {walls[seed]:.0f} s", file=sys.stderr, flush=True)
        found = list(out.glob("*/result.json"))
        if len(found) != 1:
            sys.exit(f"{out}: expected one study's result.json, found {len(found)}")
        rows[seed] = summarize(json.loads(found[0].read_text()))
    print("| seed | pick | ground-truth best | verdict | regret [95% CI] | S_less: OPE rank, truth rank "
          "| truth (discounted, se) | FQE interval covers the truth |")
    print("|---|---|---|---|---|---|---|---|")
    for seed, r in rows.items():
        g = r["regret"]
        ranks = f"{r['ope_ranking'].index('S_less') + 1}, {r['truth_ranking'].index('S_less') + 1}"
        truth = ", ".join(f"{n} {m:.1f} ({se:.1f})" for n, (m, se) in r["truth"].items())
        cov = ", ".join(f"{n} {'yes' if c else 'no'}" for n, c in r["covered"].items())
        print(f"| {seed} | {r['pick']} | {r['truth_best']} | {r['verdict']} | {g['value']:.2f} "
              f"[{g['ci_low']:.2f}, {g['ci_high']:.2f}] | {ranks} | {truth} | {cov} |")
    hits = [c for r in rows.values() for c in r["covered"].values()]
    bias = [b for r in rows.values() for b in r["bias"].values()]
    summary = {"seeds": list(rows), "within_noise": sum(r["verdict"] != "does not match" for r in rows.values()),
               "s_less_last_in_truth": sum(r["truth_ranking"][-1] == "S_less" for r in rows.values()),
               "s_less_last_in_ope": sum(r["ope_ranking"][-1] == "S_less" for r in rows.values()),
               "coverage": f"{sum(hits)}/{len(hits)}", "mean_bias": round(sum(bias) / len(bias), 2),
               "wall_s": walls, "overrides": args.overrides}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
