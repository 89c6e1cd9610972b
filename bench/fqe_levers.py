"""FQE's levers one at a time, against the ground truth, on the quick Lunar Lander state-space data.

One policy: CQL on S_orig with the quick demo's settings (``configs/lunarlander/state_space.quick.yaml``,
seed 0), valued by FQE on the union space as the study does, and rolled out greedily for its
discounted return (the truth, ``ground_truth.episodes`` episodes). Then FQE with the demo's settings
(the baseline row) and with one setting changed per row. Each row: mean V(s0) at the end, its drift
over the last 3 epochs ((max - min) / |last|, the convergence check), the error against the discounted
truth, and the wall time. The ``ensemble5`` row is the batched bootstrap ensemble (its value is the
mean over the 5 fits, its interval the documented Student-t rule).

    OMP_NUM_THREADS=1 python bench/fqe_levers.py [--steps 30000] [--only baseline,lr1e-4]

Reward scale: ``reward_x0.1`` fits FQE on rewards times 0.1 and multiplies its values back by 10.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
QUICK_CONFIG = ROOT / "configs/lunarlander/state_space.quick.yaml"


def levers(steps: int) -> dict[str, tuple[dict, float]]:  # name -> (FQEConfig overrides, reward scale)
    return {
        "baseline": ({}, 1.0),
        "lr1e-4": ({"learning_rate": 1e-4}, 1.0),
        "lr1e-3": ({"learning_rate": 1e-3}, 1.0),
        "tui1000": ({"target_update_interval": 1000}, 1.0),
        "tui50": ({"target_update_interval": 50}, 1.0),
        "steps_x2": ({"n_steps": 2 * steps}, 1.0),
        "h256x256": ({"hidden_units": [256, 256]}, 1.0),
        "reward_x0.1": ({}, 0.1),
        "ensemble5": ({"ensemble": 5, "ensemble_mode": "batched"}, 1.0),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=30_000, help="FQE steps of the baseline (the demo's 30k)")
    p.add_argument("--only", default="", help="comma-separated lever names")
    p.add_argument("--select", default="", help="comma-separated lever names to score with ope.fqe.select (BVFT "
                   "and TD error on 20%% held-out episodes) instead of the lever table")
    args = p.parse_args()

    import torch

    from rlformulate import load_config
    from rlformulate.data import sources
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.evaluation.ground_truth import rollout
    from rlformulate.formulation.spaces import offline_observations, projection_indices
    from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
    from rlformulate.ope.fqe.convergence import fqe_convergence
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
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
    space = plan.spaces["S_orig"]
    t = time.perf_counter()
    cql = fit_cql(to_mdp_dataset(offline_observations(space, dataset.frame, cfg.seed), dataset, rewards),
                  cfg.train_for("S_orig"), cfg.gamma, cfg.seed)
    g = cfg.ground_truth
    gt = rollout(cql, space, g.env, g.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                 max_episode_steps=g.max_episode_steps, reward=plan.reward)
    truth = gt.discounted_mean
    print(f"S_orig CQL: discounted truth {truth:.2f} (return {gt.return_mean:.1f}, {gt.episodes} episodes); "
          f"{time.perf_counter() - t:.0f} s", file=sys.stderr)
    union = offline_observations(plan.union, dataset.frame, cfg.seed)
    policy = ProjectedPolicy(cql, projection_indices(space, plan.union))
    init = union[dataset.initial_rows()]
    base = cfg.ope.fqe.model_copy(update={"n_steps": args.steps, "compile": False})
    if args.select:
        select(args, cfg, base, policy, union, dataset, rewards, truth)
        return
    chosen = [x for x in args.only.split(",") if x]
    rows = []
    for name, (update, scale) in levers(args.steps).items():
        if chosen and name not in chosen:
            continue
        c = base.model_validate({**base.model_dump(), **update})
        t = time.perf_counter()
        _, curve, fits = fit_fqe_ensemble(policy, union, dataset, rewards * scale, c, cfg.gamma, cfg.seed, init)
        fits, curve = fits / scale, np.asarray(curve) / scale
        est = bootstrap_ensemble_mean(fits, 2000, 0.95, seed=cfg.seed)
        conv = fqe_convergence(list(curve), c.convergence_window, c.convergence_tolerance)
        rows.append({"lever": name, "v0": est.value, "ci": [est.ci_low, est.ci_high], "drift": conv["drift"],
                     "error": est.value - truth, "rel_error": abs(est.value - truth) / max(abs(truth), 1.0),
                     "covers": bool(est.ci_low <= truth <= est.ci_high), "wall_s": time.perf_counter() - t,
                     "curve": [round(float(v), 2) for v in curve]})
        r = rows[-1]
        print(f"{name}: V(s0) {r['v0']:.2f} [{est.ci_low:.2f}, {est.ci_high:.2f}], drift {100 * r['drift']:.1f}%, "
              f"error {r['error']:+.2f}, {r['wall_s']:.0f} s", file=sys.stderr)
    print(f"\nS_orig (quick data, seed 0): discounted truth {truth:.2f}; FQE {args.steps} steps unless the lever says")
    print("| lever | V(s0) [95% CI] | drift (last 3 epochs) | error vs truth | relative error | CI holds truth | wall s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['lever']} | {r['v0']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}] | {100 * r['drift']:.1f}% | "
              f"{r['error']:+.2f} | {100 * r['rel_error']:.0f}% | {'yes' if r['covers'] else 'no'} | {r['wall_s']:.0f} |")
    print(json.dumps({"bench": "fqe_levers", "truth": truth, "truth_episodes": gt.episodes, "rows": rows}))


def select(args, cfg, base, policy, union, dataset, rewards, truth) -> None:
    """The held-out scores of ``ope.fqe.select`` (BVFT and TD error, one fit per lever) beside each lever's truth error."""
    import dataclasses

    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.ope.fqe.fit import fit_fqe
    from rlformulate.ope.fqe.select import _backup_terms, bvft_scores, split_episodes

    names = args.select.split(",")
    episodes = dataset.frame[dataset.schema.episode].to_numpy()
    train, held = split_episodes(episodes, 0.2, cfg.seed)

    def part(rows):
        sub = dataclasses.replace(dataset, frame=dataset.frame.iloc[rows].reset_index(drop=True))
        return to_mdp_dataset(union[rows], sub, rewards[rows])

    train_ds, held_ds = part(train), part(held)
    init = union[train][dataset.frame[dataset.schema.step].to_numpy()[train] == 0]
    terms = {}
    for n in names:
        c = base.model_validate({**base.model_dump(), **levers(args.steps)[n][0], "ensemble": 1})
        fqe, curve = fit_fqe(policy, train_ds, c, cfg.gamma, cfg.seed, init)
        terms[n] = _backup_terms(fqe, policy, held_ds, cfg.gamma)
        print(f"{n}: V(s0) on the training episodes {curve[-1]:.2f}", file=sys.stderr)
    q, y = np.stack([terms[n][0] for n in names]), np.stack([terms[n][1] for n in names])
    bvft, bins = bvft_scores(q, y)
    td = np.mean((q - y) ** 2, axis=1)
    print(f"\nheld-out scores, {q.shape[1]} transitions of {len(np.unique(episodes[held]))} held-out episodes "
          f"(BVFT grid {bins} x {bins}); truth {truth:.2f}")
    print("| lever | BVFT | TD error |")
    print("|---|---|---|")
    for i, n in enumerate(names):
        print(f"| {n} | {bvft[i]:.3f} | {td[i]:.3f} |")
    print(f"BVFT picks {names[int(np.argmin(bvft))]}, TD error picks {names[int(np.argmin(td))]}")
    print(json.dumps({"bench": "fqe_levers.select", "truth": truth, "levers": names, "bvft": bvft.tolist(),
                      "td": td.tolist(), "bins": bins}))


if __name__ == "__main__":
    main()
