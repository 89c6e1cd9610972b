"""The MATB-II simulator against the paper: the RB row of "Individual task performance", and true r3 returns.

Simulates N participants (ids from 100, session seeds drawn as the collector draws them), each
playing one default session (OL-UL-OL-NL-UL-NL-OL, 7.5-min blocks) with the rule-based agent
(RB), with no automation and with a uniform random agent, on the same events (common random
numbers). Prints

1. the calibration table: every cell of the paper's RB row, the simulated mean (sd) beside the
   paper's, the relative error and pass/fail at +-25 %, and the difference in standard errors of
   the two means (z; "yes" if |z| <= 2) with the +-25 % band's half-width in simulated SEs (below
   about 2, passing at this sample size is largely the luck of the draw; run more participants);
2. the RB agent's automation frequencies and rate of change of actions (no paper numbers: its
   figures carry no values);
3. the true r3 return of each agent (undiscounted, and discounted with gamma = 0.99 as the
   state-space study's ground truth is) and the differences none - RB and random - RB with
   their standard errors (Welch, unpaired; the paired SE beside it), pass if |diff| > 5 SE.

    python bench/matb_calibration.py [--participants 19] [--seed 0] [--first-id 100] [--jobs 2] [--json out.json] [--set NAME=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from multiprocessing import Pool

import numpy as np

from rlformulate.envs.matb.calibration import (
    AGENTS,
    CONSTANT_AGENTS,
    calibration_table,
    run_session,
    session_seeds,
)
from rlformulate.envs.matb.metrics import METRICS
from rlformulate.envs.matb.operator_params import with_settings


def _run(job):
    pid, seed, agent, params = job
    return run_session(pid, seed, agent, operator_params=params)


def compare(results, base="rb", others=("none", "random"), key="ret"):
    by = {a: {r.participant: getattr(r, key) for r in results if r.agent == a} for a in AGENTS + CONSTANT_AGENTS}
    out = {}
    for a in others:
        pids = sorted(set(by[a]) & set(by[base]))
        x, y = np.array([by[a][p] for p in pids]), np.array([by[base][p] for p in pids])
        n = len(pids)
        diff = float(x.mean() - y.mean())
        se = math.sqrt(x.var(ddof=1) / n + y.var(ddof=1) / n)
        se_paired = float((x - y).std(ddof=1) / math.sqrt(n))
        out[f"{a}-{base}"] = {"diff": diff, "se": se, "z": diff / se, "se_paired": se_paired,
                              "z_paired": diff / se_paired, "pass": bool(abs(diff) > 5 * se)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=19)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first-id", type=int, default=100, help="first participant id (ids are consecutive)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--agents", default=",".join(AGENTS), help="comma-separated: rb, none, random and the constant policies always_sysmon, always_tracking, "
                         "always_resman, always_comm")
    ap.add_argument("--json", default=None, help="write the results as JSON here ('-' = stdout only)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="an operator constant (OperatorParams field) other than the calibrated one; repeatable")
    args = ap.parse_args(argv)
    try:
        params = with_settings(args.set)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    bad = [a for a in agents if a not in AGENTS + CONSTANT_AGENTS]
    if bad:
        print(f"--agents: unknown {', '.join(bad)}; use {', '.join(AGENTS + CONSTANT_AGENTS)}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    jobs = [(pid, s, a) for pid, s in session_seeds(args.participants, args.seed, args.first_id) for a in agents]
    jobs = [(*j, params) for j in jobs]
    if args.jobs > 1:
        with Pool(args.jobs) as pool:
            results = pool.map(_run, jobs, chunksize=4)
    else:
        results = [_run(j) for j in jobs]
    elapsed = time.perf_counter() - started
    rb = [r for r in results if r.agent == "rb"]
    out: dict = {"participants": args.participants, "seed": args.seed, "first_id": args.first_id,
                 "seconds": round(elapsed, 1)}
    if rb:
        table = calibration_table(rb)
        out["calibration"] = table
        print(f"RB with {len(rb)} simulated participants vs the paper's RB row (19 participants), tolerance 25%")
        print("| metric | cond | simulated mean (sd) | paper mean (sd) | rel. error | within 25% | z | within 2 SE "
              "| band / SE |")
        print("|---|---|---|---|---|---|---|---|---|")
        for row in table:
            print(f"| {row['metric']} | {row['condition']} | {row['sim_mean']:.2f} ({row['sim_sd']:.2f}) | "
                  f"{row['paper_mean']:.2f} ({row['paper_sd']:.2f}) | {row['rel_error']:+.0%} | "
                  f"{'pass' if row['pass'] else 'FAIL'} | {row['z']:+.1f} | {'yes' if row['consistent'] else 'no'} | "
                  f"{row['band_se']:.1f} |")
        n_pass = sum(r["pass"] for r in table)
        n_consistent = sum(r["consistent"] for r in table)
        n_luck = sum(r["band_se"] < 2 for r in table)
        print(f"{n_pass}/{len(table)} cells within 25%; {n_consistent}/{len(table)} within 2 SE of the paper's mean; "
              f"{n_luck} cells have a 25% band narrower than 2 simulated SEs\n")
        out["cells_passed"] = n_pass
        out["cells_consistent"] = n_consistent
        extra = {}
        for agent in agents:
            rs = [r for r in results if r.agent == agent]
            extra[agent] = {f"{c}/{m}": float(np.nanmean([r.values[(c, m)] for r in rs]))
                            for m in METRICS if m.startswith(("automation", "action"))
                            for c in ("UL", "NL", "OL", "overall")}
        out["automation"] = extra
        print("RB automation (mean share of decisions): " + ", ".join(
            f"{k.replace('automation_freq_', '')}={v:.2f}" for k, v in extra["rb"].items() if k.startswith("overall/")))
    returns = {a: {"ret_mean": float(np.mean([r.ret for r in results if r.agent == a])),
                   "ret_sd": float(np.std([r.ret for r in results if r.agent == a], ddof=1)),
                   "disc_mean": float(np.mean([r.discounted for r in results if r.agent == a])),
                   "disc_sd": float(np.std([r.discounted for r in results if r.agent == a], ddof=1))}
               for a in agents}
    out["returns"] = returns
    print("\n| agent | r3 return mean (sd) | discounted (gamma 0.99) mean (sd) |\n|---|---|---|")
    for a, v in returns.items():
        print(f"| {a} | {v['ret_mean']:.1f} ({v['ret_sd']:.1f}) | {v['disc_mean']:.2f} ({v['disc_sd']:.2f}) |")
    if "rb" in agents and len(agents) > 1:
        others = [a for a in agents if a != "rb"]
        out["compare"] = {"return": compare(results, others=others, key="ret"),
                          "discounted": compare(results, others=others, key="discounted")}
        print("\n| comparison | measure | diff | SE (Welch) | diff/SE | paired SE | > 5 SE |\n|---|---|---|---|---|---|---|")
        for measure, comps in out["compare"].items():
            for name, c in comps.items():
                print(f"| {name} | {measure} | {c['diff']:.1f} | {c['se']:.1f} | {c['z']:.1f} | {c['se_paired']:.1f} "
                      f"| {'pass' if c['pass'] else 'FAIL'} |")
    print(f"\n{len(results)} sessions in {elapsed:.1f} s")
    if args.json == "-":
        print(json.dumps(out))
    elif args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
