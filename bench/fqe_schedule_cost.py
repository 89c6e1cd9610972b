"""What a learning-rate schedule costs one FQE fit: the cosine schedule with Adam fused, with Adam unfused, and none.

The quick demo's FQE as shipped (least squares, LayerNorm, ``lr_schedule: cosine``, batch 256, 2x128) on the
quick study's data, one d3rlpy fit through the fast trainer, on one thread, in interleaved rounds:

- ``cosine``: today's fit: d3rlpy's cosine scheduler, with Adam as PyTorch's fused CPU kernel
  (``rlformulate.training.fast.loop.FusedAdam`` points the scheduler at the fused optimizer);
- ``cosine_unfused``: the same with ``fused_adam=False``: what a fit with a scheduler ran before the fused
  optimizer took schedulers (the baseline of this bench);
- ``constant``: ``lr_schedule: constant``, fused.

Each fit is compiled as the study would compile it (``compile: auto``: fits of 30k steps or more; the default
6,000 steps run eager; ``--eager`` forces eager). Times are
the whole fit's wall time; a ratio is the median over rounds of the paired ratios to ``cosine_unfused``. Prints a
table, then one JSON line.

    OMP_NUM_THREADS=1 python bench/fqe_schedule_cost.py [--steps 6000] [--rounds 3] [--eager]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/procstat.py, bench/fqe_batched.py
from fqe_batched import quick_setup
from procstat import OthersCPU, machine

METHODS = {"cosine": ("cosine", True), "cosine_unfused": ("cosine", False), "constant": ("constant", True)}


def fit_once(policy, dataset, union, rewards, fqe_cfg, gamma: float, seed: int, fused: bool) -> float:
    import d3rlpy

    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.ope.fqe.build import make_fqe
    from rlformulate.training.epochs import fit_epochs

    mdp = to_mdp_dataset(union, dataset, rewards)
    started = time.perf_counter()
    d3rlpy.seed(seed)
    fqe = make_fqe(policy, fqe_cfg, gamma)
    for _ in fit_epochs(fqe, mdp, fqe_cfg, experiment_name="fqe", with_timestamp=False, show_progress=False,
                        save_interval=10**9, logger_adapter=d3rlpy.logging.NoopAdapterFactory(), fused_adam=fused):
        pass
    return time.perf_counter() - started


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=6000, help="gradient steps per fit (3 epochs)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--eager", action="store_true", help="eager fits instead of the study's compile: auto")
    args = p.parse_args()
    info = machine()
    cfg, dataset, rewards, union, policy, _ = quick_setup()
    compiled = None
    times: dict[str, list[float]] = {}
    others: dict[str, list[float]] = {}
    for r in range(args.rounds):
        for method, (schedule, fused) in METHODS.items():
            update = {"lr_schedule": schedule, "n_steps": args.steps, "n_steps_per_epoch": args.steps // 3}
            if args.eager:
                update["compile"] = False
            fqe_cfg = cfg.ope.fqe.model_copy(update=update)
            compiled = fqe_cfg.compiled
            with OthersCPU() as o:
                times.setdefault(method, []).append(
                    fit_once(policy, dataset, union, rewards, fqe_cfg, cfg.gamma, cfg.seed + r, fused))
            others.setdefault(method, []).append(o.cores)
            print(f"round {r + 1}: {method}: {times[method][-1]:.1f} s", file=sys.stderr)
    base = np.array(times["cosine_unfused"])
    print(f"\nFQE fits of {args.steps} steps on {dataset.n_transitions} transitions, 1 thread, median of {args.rounds} "
          f"rounds ({'compiled' if compiled else 'eager'})")
    print("| method | wall s | steps/s | x cosine_unfused | other CPU (cores) |")
    print("|---|---|---|---|---|")
    rows = []
    for method in METHODS:
        t = np.array(times[method])
        rows.append({"method": method, "wall_s": float(np.median(t)), "steps_per_s": args.steps / float(np.median(t)),
                     "ratio_to_unfused": float(np.median(t / base)), "others_cores": float(np.max(others[method]))})
        r = rows[-1]
        print(f"| {method} | {r['wall_s']:.1f} | {r['steps_per_s']:.0f} | {r['ratio_to_unfused']:.2f} | "
              f"{r['others_cores']:.2f} |")
    print(json.dumps({"bench": "fqe_schedule_cost", "steps": args.steps, "rounds": args.rounds, "compiled": bool(compiled),
                      "n_transitions": dataset.n_transitions, "machine": info, "rows": rows}))


if __name__ == "__main__":
    main()
