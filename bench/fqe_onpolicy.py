"""FQE on a behaviour's own episodes against their Monte Carlo return: the check with an exact answer in the data.

On the quick Lunar Lander data (``configs/lunarlander/state_space.quick.yaml``, ``--seed``), the episodes
that one behaviour logged (gymnasium's heuristic at epsilon 0.05, 0.25 or 0.7) are on-policy data for
that behaviour. FQE of that behaviour (``EpsilonSoftPolicy`` of the heuristic: FQE's expected target),
fitted on those episodes alone, must then agree with the mean discounted return of the same episodes
from their first states, up to that mean's standard error: no extrapolation is involved, every
(s', pi(s')) the target needs has been logged by pi itself. Only behaviours whose episodes all ended
in a terminal are compared (a truncated episode's return is not its value).

Per behaviour: the episodes, the Monte Carlo mean ± se, FQE's V(s0) on the same initial states, its
per-epoch curve and the error. ``--set`` overrides an ``ope.fqe`` setting (``loss=squared``,
``n_steps=90000``); ``--space S_orig`` fits on the candidate's space instead of the union space.

    OMP_NUM_THREADS=1 python bench/fqe_onpolicy.py [--seed 0] [--behaviors 0.05,0.7] [--set loss=squared]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fqe_bias import QUICK_CONFIG, ROOT, HeuristicPolicy, fqe_overrides


def discounted_returns(rewards: np.ndarray, episodes: np.ndarray, gamma: float) -> dict[int, float]:
    """Each episode's discounted return from its first row (rows in episode order, steps in time order)."""
    out = {}
    for e in np.unique(episodes):
        r = rewards[episodes == e]
        out[int(e)] = float(np.sum(r * gamma ** np.arange(len(r))))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--behaviors", default="0.05,0.7", help="the heuristic's epsilons whose episodes to use")
    p.add_argument("--space", default="union", help="'union' (as the study) or a candidate's name")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="FQE_KEY=VALUE")
    args = p.parse_args()

    from rlformulate import load_config
    from rlformulate.data import sources
    from rlformulate.formulation.spaces import offline_observations, projection_indices
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.policies.wrappers import EpsilonSoftPolicy
    from rlformulate.studies.state_space import plan_study
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    torch.set_num_threads(1)
    quiet_d3rlpy_logs()
    cfg = load_config(QUICK_CONFIG, [f"seed={args.seed}", f"dataset.collect.seed={args.seed}"])
    path = sources.ensure_dataset(cfg.dataset, ROOT / "outputs/datasets", show_progress=False)
    dataset = sources.open_dataset(cfg.dataset, path)
    plan = plan_study(cfg, dataset)
    rewards = plan.reward.relabel(dataset)
    frame, schema = dataset.frame, dataset.schema
    space = plan.union if args.space == "union" else plan.spaces[args.space]
    obs = offline_observations(space, frame, cfg.seed)
    index = projection_indices(plan.spaces["S_orig"], space)
    episodes = frame[schema.episode].to_numpy()
    fqe_cfg = cfg.ope.fqe.model_validate({**cfg.ope.fqe.model_dump(), "compile": False, **fqe_overrides(args.sets)})
    returns = discounted_returns(rewards, episodes, cfg.gamma)
    first = frame.groupby(schema.episode).first()
    ended = frame.groupby(schema.episode)[["terminal", "truncated"]].last()

    rows = []
    for eps in [float(x) for x in args.behaviors.split(",") if x]:
        mine = first.index[(first["behavior_policy"] == "heuristic") & np.isclose(first["behavior_epsilon"], eps)]
        if len(mine) == 0:
            raise SystemExit(f"--behaviors: no heuristic episodes with epsilon {eps} in the data")
        if not ended.loc[mine, "terminal"].all():
            print(f"epsilon {eps}: {int((~ended.loc[mine, 'terminal']).sum())} of {len(mine)} episodes were "
                  "truncated; their return is not their value: skipped", file=sys.stderr)
            continue
        keep = np.isin(episodes, mine)
        sub = dataclasses.replace(dataset, frame=frame[keep].reset_index(drop=True))
        start = np.intersect1d(dataset.initial_rows(), np.flatnonzero(keep))  # (n_episodes,) their first rows
        policy = EpsilonSoftPolicy(HeuristicPolicy(index), schema.action_size, eps, seed=args.seed)
        t = time.perf_counter()
        _, curve, fits = fit_fqe_ensemble(policy, obs[keep], sub, rewards[keep], fqe_cfg, cfg.gamma, cfg.seed,
                                          obs[start])
        mc = np.array([returns[int(e)] for e in episodes[start]])
        v0 = float(fits.mean())
        rows.append({"epsilon": eps, "episodes": len(mine), "transitions": int(keep.sum()),
                     "mc": float(mc.mean()), "mc_se": float(mc.std(ddof=1) / np.sqrt(len(mc))), "v0": v0,
                     "error": v0 - float(mc.mean()), "curve": [round(float(c), 2) for c in curve],
                     "wall_s": round(time.perf_counter() - t, 1)})
        r = rows[-1]
        print(f"epsilon {eps}: MC {r['mc']:.2f} ± {r['mc_se']:.2f}, FQE {v0:.2f} (error {r['error']:+.2f}), "
              f"curve {r['curve']}, {r['wall_s']:.0f} s", file=sys.stderr, flush=True)
    sets = " ".join(args.sets) or "the demo's"
    print(f"\nquick data seed {args.seed}, space {args.space}, FQE settings: {sets} ({fqe_cfg.n_steps} steps, "
          f"loss {fqe_cfg.loss})")
    print("| heuristic ε | episodes (transitions) | MC discounted return ± se | FQE V(s0) | error |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['epsilon']} | {r['episodes']} ({r['transitions']:,}) | {r['mc']:.2f} ± {r['mc_se']:.2f} "
              f"| {r['v0']:.2f} | {r['error']:+.2f} |")
    print(json.dumps({"bench": "fqe_onpolicy", "seed": args.seed, "space": args.space, "sets": args.sets,
                      "rows": rows}))


if __name__ == "__main__":
    main()
