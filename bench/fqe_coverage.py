"""Coverage of FQE's interval of the true value: one fit (initial-state bootstrap) against an ensemble.

On the 4-state chain of tests/test_policies.py (exact value by dynamic programming), many logged
datasets are drawn; on each, FQE values the chain policy with ``ope.fqe.ensemble`` = 1 and = K, and
we count how often the interval holds the truth. Prints a table and one JSON line.

The chain is deterministic with one initial state: the datasets differ only in which transitions
were logged, so the intervals are nearly 0 wide and mostly show FQE's truncation bias. A stochastic
MDP is needed before these counts mean coverage.

    python bench/fqe_coverage.py [--datasets 20] [--ensemble 5] [--episodes 40] [--confidence 0.9]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ helpers: the chain and its DP value

from rlformulate.config.sections import CandidateConfig, FQEConfig  # noqa: E402
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean  # noqa: E402
from rlformulate.policies import ProjectedPolicy  # noqa: E402
from rlformulate.spaces import build_space, offline_observations, projection_indices  # noqa: E402
from rlformulate.train import fit_fqe_ensemble, quiet_d3rlpy_logs  # noqa: E402
from tests.test_policies import GAMMA, TablePolicy, dp_value, logged_chain  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--datasets", type=int, default=20)
    p.add_argument("--ensemble", type=int, default=5)
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--confidence", type=float, default=0.9)
    args = p.parse_args()
    quiet_d3rlpy_logs()
    truth, started = dp_value(), time.perf_counter()
    hits = {1: [], args.ensemble: []}
    widths = {1: [], args.ensemble: []}
    for d in range(args.datasets):
        data = logged_chain(n_episodes=args.episodes, seed=100 + d)
        space = build_space(CandidateConfig(name="S", features=["s0", "s1", "s2"]), data.schema.features, 0)
        obs = offline_observations(space, data.frame, seed=0)
        policy = ProjectedPolicy(TablePolicy(), projection_indices(space, space))
        init = obs[data.initial_rows()]
        for k in hits:
            cfg = FQEConfig(n_steps=args.steps, n_steps_per_epoch=args.steps, learning_rate=1e-3, batch_size=64,
                            target_update_interval=100, hidden_units=[64, 64], ensemble=k)
            _, _, fits = fit_fqe_ensemble(policy, obs, data, data.frame["r.task"].to_numpy(), cfg, GAMMA, d, init)
            est = bootstrap_ensemble_mean(fits, 2000, args.confidence, seed=d)
            hits[k].append(est.ci_low <= truth <= est.ci_high)
            widths[k].append(est.ci_high - est.ci_low)
        print(f"dataset {d + 1}/{args.datasets}: " + ", ".join(f"K={k} covered {sum(h)}/{len(h)}" for k, h in hits.items()),
              file=sys.stderr, flush=True)
    rows = {k: {"coverage": float(np.mean(h)), "mean_width": float(np.mean(widths[k]))} for k, h in hits.items()}
    print(f"chain MDP, truth {truth:.3f}, {args.datasets} datasets of {args.episodes} episodes, nominal "
          f"{args.confidence:.0%}, FQE {args.steps} steps:")
    for k, r in rows.items():
        print(f"  ensemble {k}: coverage {r['coverage']:.0%}, mean interval width {r['mean_width']:.3f}")
    print(json.dumps({"nominal": args.confidence, "datasets": args.datasets, "episodes": args.episodes,
                      "steps": args.steps, "truth": truth, "by_ensemble": rows,
                      "seconds": round(time.perf_counter() - started, 1)}))


if __name__ == "__main__":
    main()
