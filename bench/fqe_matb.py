"""FQE's settings on a finished MATB state-space study: fit again for some candidates, against their recorded truth.

Reuses a finished ``configs/matb/state_space.yaml`` run: its stored dataset (``<output-dir>/datasets``), the
candidates' trained CQL policies and their discounted ground truth (``<study>/result.json``). Only FQE is fitted
again, on the union space as the study does, with ``ope.fqe`` changed by ``--set``; nothing is trained or rolled
out, so a setting costs one FQE fit per candidate. Prints V(s0), its 95% interval (``--cluster participant``: the
cluster bootstrap of ``ope.bootstrap.cluster``) and whether it holds the truth, the error against the truth, the
drift over the last 3 epochs (the convergence check) and the per-epoch curve.

    OMP_NUM_THREADS=1 python bench/fqe_matb.py --output-dir DIR --names S_task \\
        --set loss=squared --set layer_norm=true --set lr_schedule=cosine --set learning_rate=1e-3
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/matb/state_space.yaml"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--output-dir", type=Path, required=True, help="the output directory of a finished study run")
    p.add_argument("--config", type=Path, default=CONFIG, help="the study's config (its data and FQE settings)")
    p.add_argument("--names", default="S_task", help="comma-separated candidate names")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override of ope.fqe")
    p.add_argument("--cluster", default=None, help="ope.bootstrap.cluster: resample this column's clusters")
    args = p.parse_args()

    import torch

    from rlformulate import load_config
    from rlformulate.config.load import ConfigError
    from rlformulate.data import sources
    from rlformulate.formulation.spaces import offline_observations, projection_indices
    from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
    from rlformulate.ope.clusters import resampled_units, row_clusters
    from rlformulate.ope.fqe.convergence import fqe_convergence
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.ope.fqe.inputs import fqe_view
    from rlformulate.policies.wrappers import ProjectedPolicy, RandomPolicy
    from rlformulate.studies.state_space.evaluate import is_baseline
    from rlformulate.studies.state_space.plan import plan_study
    from rlformulate.tracking.registry import load_checked_policy
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    torch.set_num_threads(1)
    quiet_d3rlpy_logs()
    try:
        cfg = load_config(args.config, [f"ope.fqe.{pair}" for pair in args.set])
    except ConfigError as exc:  # names the field
        print(f"--set: {exc}", file=sys.stderr)
        return 2
    result = json.loads((args.output_dir / cfg.name / "result.json").read_text())
    candidates = {c["name"]: c for c in result["candidates"] if c["status"] == "finished"}
    path = sources.ensure_dataset(cfg.dataset, args.output_dir / "datasets", show_progress=False)
    dataset = sources.open_dataset(cfg.dataset, path)
    plan = plan_study(cfg, dataset)
    rewards = plan.reward.relabel(dataset)
    union = offline_observations(plan.union, dataset.frame, cfg.seed)
    fqe = cfg.ope.fqe
    clusters = row_clusters(dataset, args.cluster)
    print(f"FQE {' '.join(args.set) or '(as configured)'}: {fqe.n_steps} steps; unit: {args.cluster or 'initial state'}")
    print("| candidate | truth | V(s0) [95% CI] | holds | error | drift | wall s | V(s0) per epoch |")
    print("|---|---|---|---|---|---|---|---|")
    for name in [n for n in args.names.split(",") if n]:
        c = candidates[name]
        algo = (RandomPolicy(dataset.schema.action_size, cfg.seed) if is_baseline(cfg, name)
                else load_checked_policy(c["policy_dir"])[1])
        policy = ProjectedPolicy(algo, projection_indices(plan.spaces[name], plan.union))
        policy, inputs, init = fqe_view(fqe, policy, union, dataset)  # as the study: standardize, time_feature
        started = time.perf_counter()
        _, curve, fits = fit_fqe_ensemble(policy, inputs, dataset, rewards, fqe, cfg.gamma, cfg.seed, init, clusters)
        est = bootstrap_ensemble_mean(resampled_units(fits, dataset, clusters), 2000, 0.95, seed=cfg.seed)
        value, truth = est.value, c["ground_truth"]["discounted_mean"]
        drift = fqe_convergence(list(curve), fqe.convergence_window, fqe.convergence_tolerance)["drift"]
        print(f"| {name} | {truth:.1f} | {value:.1f} [{est.ci_low:.1f}, {est.ci_high:.1f}] | "
              f"{'yes' if est.ci_low <= truth <= est.ci_high else 'no'} | {100 * (value - truth) / abs(truth):+.1f}% | {'n/a' if drift is None else f'{100 * drift:.1f}%'} | "
              f"{time.perf_counter() - started:.0f} | {' '.join(f'{v:.1f}' for v in curve)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
