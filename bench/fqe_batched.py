"""The bootstrap FQE ensemble's cost: one FQE fit against K = 5 fits trained together, side by side, on one thread.

One run, one Lunar Lander table (the quick study's data: heuristic lander at three noise levels and
random episodes, about 36k transitions, cached under outputs/datasets), one policy (a short CQL fit
on S_orig, evaluated through ``ProjectedPolicy`` as the study does). For each FQE setting (the quick
demo's: batch 256, 2x128; the paper-scale configs': batch 128, 2x256) and in interleaved rounds:

- ``one``: ``fit_fqe_ensemble`` with ``ensemble: 1``, one d3rlpy fit on all the data (fast trainer, eager);
- ``one_compiled``: the same, compiled (what ``compile: auto`` picks for fits of 30k steps or more);
- ``batched5``: ``ensemble: 5, ensemble_mode: batched`` (``rlformulate.ope.fqe.batched``);
- ``sequential5`` (``--sequential``): ``ensemble: 5, ensemble_mode: sequential``, five fits in a row.

Each is the whole call's wall time (resampling, datasets, model building, target actions, the
per-epoch V(s0) included); a ratio is the median over rounds of the paired ratios. Prints a
table, then one JSON line.

    OMP_NUM_THREADS=1 python bench/fqe_batched.py [--steps 6000] [--rounds 3] [--sequential]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/procstat.py
from procstat import OthersCPU, machine

QUICK_CONFIG = ROOT / "configs/lunarlander/state_space.quick.yaml"
SETTINGS = {
    "quick": {"batch_size": 256, "hidden_units": [128, 128], "learning_rate": 3e-4, "target_update_interval": 200},
    "paper": {"batch_size": 128, "hidden_units": [256, 256], "learning_rate": 1e-4, "target_update_interval": 100},
}


def quick_setup():
    """The quick study's data on the union space and a short CQL on S_orig to evaluate (1 thread):
    (cfg, dataset, rewards, union observations, policy, initial observations)."""
    import torch

    from rlformulate import load_config
    from rlformulate.data import sources
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.formulation.spaces import offline_observations, projection_indices
    from rlformulate.policies.wrappers import ProjectedPolicy
    from rlformulate.studies.state_space import plan_study
    from rlformulate.training.cql import fit_cql
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    torch.set_num_threads(1)
    quiet_d3rlpy_logs()
    cfg = load_config(QUICK_CONFIG, [])
    path = sources.ensure_dataset(cfg.dataset, ROOT / "outputs/datasets", show_progress=False)
    dataset = sources.open_dataset(cfg.dataset, path)
    plan = plan_study(cfg, dataset)
    rewards = plan.reward.relabel(dataset)
    own = offline_observations(plan.spaces["S_orig"], dataset.frame, cfg.seed)
    cql = fit_cql(to_mdp_dataset(own, dataset, rewards),
                  cfg.train.model_copy(update={"n_steps": 2000, "n_steps_per_epoch": 1000}), cfg.gamma, cfg.seed)
    union = offline_observations(plan.union, dataset.frame, cfg.seed)
    policy = ProjectedPolicy(cql, projection_indices(plan.spaces["S_orig"], plan.union))
    return cfg, dataset, rewards, union, policy, union[dataset.initial_rows()]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=6000, help="gradient steps per fit (3 epochs)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--k", type=int, default=5)
    p.add_argument("--sequential", action="store_true", help="also time K sequential fits (K times longer)")
    p.add_argument("--no-compiled", action="store_true", help="skip the compiled single fit")
    args = p.parse_args()
    info = machine()

    from rlformulate.ope.fqe.fit import fit_fqe_ensemble

    cfg, dataset, rewards, union, policy, init = quick_setup()
    epoch = args.steps // 3

    methods = {"one": {"ensemble": 1, "compile": False}}
    if not args.no_compiled:
        methods["one_compiled"] = {"ensemble": 1, "compile": True}
    methods[f"batched{args.k}"] = {"ensemble": args.k, "ensemble_mode": "batched", "compile": False}
    if args.sequential:
        methods[f"sequential{args.k}"] = {"ensemble": args.k, "ensemble_mode": "sequential", "compile": False}
    times: dict[tuple[str, str], list[float]] = {}
    others: dict[tuple[str, str], list[float]] = {}
    for r in range(args.rounds):
        for setting, s in SETTINGS.items():
            for method, m in methods.items():
                fqe_cfg = cfg.ope.fqe.model_copy(update={**s, **m, "n_steps": args.steps, "n_steps_per_epoch": epoch})
                with OthersCPU() as o:
                    t = time.perf_counter()
                    fit_fqe_ensemble(policy, union, dataset, rewards, fqe_cfg, cfg.gamma, cfg.seed + r, init)
                    times.setdefault((setting, method), []).append(time.perf_counter() - t)
                others.setdefault((setting, method), []).append(o.cores)
                print(f"round {r + 1}: {setting} {method}: {times[(setting, method)][-1]:.1f} s", file=sys.stderr)

    rows = []
    print(f"\nFQE fits of {args.steps} steps on {dataset.n_transitions} transitions, 1 thread, median of {args.rounds} rounds")
    print("| setting | method | wall s | steps/s per fit | x one fit | other CPU (cores) |")
    print("|---|---|---|---|---|---|")
    for setting in SETTINGS:
        base = np.array(times[(setting, "one")])
        for method, m in methods.items():
            t = np.array(times[(setting, method)])
            ratio = float(np.median(t / base))
            k = m["ensemble"]
            rows.append({"setting": setting, "method": method, "wall_s": float(np.median(t)), "ratio_to_one": ratio,
                         "steps_per_s_per_fit": k * args.steps / float(np.median(t)),
                         "others_cores": float(np.max(others[(setting, method)]))})
            r = rows[-1]
            print(f"| {setting} | {method} | {r['wall_s']:.1f} | {r['steps_per_s_per_fit']:.0f} | {ratio:.2f} | "
                  f"{r['others_cores']:.2f} |")
    print(json.dumps({"bench": "fqe_batched", "steps": args.steps, "k": args.k, "rounds": args.rounds,
                      "n_transitions": dataset.n_transitions, "machine": info, "rows": rows}))


if __name__ == "__main__":
    main()
