"""Coverage of FQE's interval of the true discounted value: one fit (initial-state bootstrap) against an ensemble.

On the stochastic MDP of tests/mdp.py (6 states, 3 actions, stochastic transitions and rewards, four
initial states drawn from d0; exact value by solving the Bellman equation), many datasets are logged
by a stochastic behaviour policy; on each, FQE values a deterministic table policy with
``ope.fqe.ensemble`` = 1 and = K, and we count how often the interval holds the truth.

The estimand is the population value J = sum_s d0(s) V(s): each dataset draws its own initial states,
and the interval's initial-state bootstrap is there to account for that. The coverage of the
"logged" truth (the DP value averaged over the dataset's own initial states) is printed too.

Optionally (``--chain-datasets``), the same on the deterministic 4-state chain of tests/policies/test_wrappers.py:
one initial state and no noise, so its intervals are about 0 wide and only show FQE's truncation bias.

Prints a table and one JSON line.

    python bench/fqe_coverage.py [--datasets 60] [--ensemble 5] [--episodes 60] [--steps 500] [--confidence 0.9]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ helpers: the MDPs and their DP values

from rlformulate.config.sections import FQEConfig  # noqa: E402
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean  # noqa: E402
from rlformulate.training.epochs import quiet_d3rlpy_logs  # noqa: E402
from tests.mdp import (  # noqa: E402
    COVERAGE_MU,
    COVERAGE_TABLE,
    coverage_runs,
    fqe_initial_values,
    make_coverage_mdp,
)
from tests.policies.test_wrappers import GAMMA, TABLE, dp_value, logged_chain  # noqa: E402


def summarise(runs: dict, truth: float) -> dict:
    """Per K: coverage of ``truth`` with its binomial SE, coverage of the logged truth, mean width, bias, sd."""
    rows = {}
    for k, r in runs.items():
        hit = (r["low"] <= truth) & (truth <= r["high"])
        n = hit.size
        rows[k] = {"coverage": float(hit.mean()), "coverage_se": float(np.sqrt(hit.mean() * (1 - hit.mean()) / n)),
                   "coverage_logged_truth": float(((r["low"] <= r["logged_truth"])
                                                   & (r["logged_truth"] <= r["high"])).mean()),
                   "mean_width": float(np.mean(r["high"] - r["low"])),
                   "bias": float(np.mean(r["value"] - truth)), "sd": float(np.std(r["value"], ddof=1))}
    return rows


def chain_runs(cfg: FQEConfig, ensembles: list[int], n_datasets: int, n_episodes: int, confidence: float) -> dict:
    out = {k: {"value": [], "low": [], "high": [], "logged_truth": []} for k in ensembles}
    for d in range(n_datasets):
        data = logged_chain(n_episodes=n_episodes, seed=100 + d)
        for k in ensembles:
            fits = fqe_initial_values(data, TABLE, cfg.model_copy(update={"ensemble": k}), GAMMA, d)
            est = bootstrap_ensemble_mean(fits, 2000, confidence, seed=d)
            for key, x in (("value", est.value), ("low", est.ci_low), ("high", est.ci_high), ("logged_truth", dp_value())):
                out[k][key].append(x)
    return {k: {key: np.array(x) for key, x in r.items()} for k, r in out.items()}


def print_table(title: str, rows: dict, confidence: float) -> None:
    print(title)
    print(f"  {'K':>3}  {'nominal':>7}  {'coverage':>15}  {'cov. logged s0':>14}  {'mean width':>10}  {'bias':>7}  {'sd':>6}")
    for k, r in rows.items():
        print(f"  {k:>3}  {confidence:>7.0%}  {r['coverage']:>7.0%} ± {r['coverage_se']:<5.0%}  "
              f"{r['coverage_logged_truth']:>14.0%}  {r['mean_width']:>10.3f}  {r['bias']:>+7.3f}  {r['sd']:>6.3f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--datasets", type=int, default=60)
    p.add_argument("--ensemble", type=int, default=5)
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--confidence", type=float, default=0.9)
    p.add_argument("--chain-datasets", type=int, default=0, help="also the deterministic chain (0: skip)")
    p.add_argument("--save", type=Path, help="also write every dataset's (K, n0) FQE values here (.npz)")
    args = p.parse_args()
    torch.set_num_threads(1)
    quiet_d3rlpy_logs()
    started, ensembles = time.perf_counter(), [1, args.ensemble]
    cfg = FQEConfig(n_steps=args.steps, n_steps_per_epoch=args.steps, learning_rate=1e-2, batch_size=128,
                    target_update_interval=20, hidden_units=[32])
    mdp = make_coverage_mdp()
    truth = mdp.value(np.eye(mdp.n_actions)[COVERAGE_TABLE])
    runs = coverage_runs(mdp, COVERAGE_MU, COVERAGE_TABLE, cfg, ensembles, args.datasets, args.episodes,
                         args.confidence, on_dataset=lambda d: print(f"dataset {d + 1}/{args.datasets}", file=sys.stderr,
                                                                     flush=True))
    if args.save:
        np.savez(args.save, truth=truth, **{f"K{k}_d{d}": f for k, r in runs.items() for d, f in enumerate(r["fits"])})
    rows = summarise(runs, truth)
    print_table(f"stochastic MDP (tests/mdp.py), truth J = {truth:.3f}, {args.datasets} datasets of {args.episodes} "
                f"episodes, FQE {args.steps} steps:", rows, args.confidence)
    result = {"nominal": args.confidence, "datasets": args.datasets, "episodes": args.episodes, "steps": args.steps,
              "truth": truth, "by_ensemble": rows}
    if args.chain_datasets:
        chain_cfg = cfg.model_copy(update={"n_steps": 1000, "n_steps_per_epoch": 1000})
        chain = summarise(chain_runs(chain_cfg, ensembles, args.chain_datasets, 40, args.confidence), dp_value())
        print_table(f"deterministic chain (tests/policies/test_wrappers.py), truth {dp_value():.3f}, {args.chain_datasets} "
                    "datasets of 40 episodes, FQE 1000 steps:", chain, args.confidence)
        result["chain"] = {"datasets": args.chain_datasets, "truth": dp_value(), "by_ensemble": chain}
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
