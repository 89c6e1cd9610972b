"""Where FQE's bias comes from: FQE on policies in the data's support (the heuristic that logged it) and off it (CQL).

Quick Lunar Lander state-space data (``configs/lunarlander/state_space.quick.yaml``, ``--seed``; its
behaviour is the random policy and gymnasium's heuristic at epsilon 0.05, 0.25 and 0.7). Each policy
is valued by FQE on the union space exactly as the study does (the demo's FQE settings unless
``--set`` changes them) and rolled out for its discounted return (the truth, 30 episodes). Policies:

- ``heuristic``: the heuristic itself, greedy (deterministic): nearly every logged heuristic step's action;
- ``heuristic_eps0.05`` / ``heuristic_eps0.25``: the two behaviours that logged 60 of the 130 episodes
  (stochastic: FQE's expected target, ``rlformulate.ope.fqe.expected``);
- ``cql``: CQL on S_orig with the demo's settings (the study's candidate);
- ``cql_indep``: the same CQL trained on *another* seed's data (``seed + 100``), valued on this seed's data:
  a policy that was not chosen by the same data's errors as FQE's (the optimizer's curse test).

Per policy: the share of logged states where its greedy action differs from the logged action
(``mismatch``, 1 - E pi(a_logged | s) for a stochastic policy) and from the heuristic's action, FQE's
mean V(s0) per epoch, its final value and the error against the truth (with ``ensemble=K``, the mean of the K
fits; each fit's mean V(s0) is in the JSON line's ``v0_members``). ``--set`` takes any ``ope.fqe`` field, e.g.
``--set ensemble=5 --set pessimism=1`` for the pessimistic target from the ensemble's spread, or
``--set ensemble=5 --set prior_scale=100`` for randomized prior functions.

    OMP_NUM_THREADS=1 python bench/fqe_bias.py [--seed 0] [--policies heuristic,cql] [--set n_steps=30000 ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
QUICK_CONFIG = ROOT / "configs/lunarlander/state_space.quick.yaml"
POLICIES = ("heuristic", "heuristic_eps0.05", "heuristic_eps0.25", "cql", "cql_indep")


class HeuristicPolicy:
    """gymnasium's discrete ``heuristic`` controller, vectorised; reads x, y, vx, vy, angle, ang. vel., legs at ``index``."""

    observation_scaler = None

    def __init__(self, index):
        self.index = torch.as_tensor(np.asarray(index, dtype=np.int64))
        self.impl = self

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B,)
        s = x.index_select(1, self.index.to(x.device)).double()
        angle_targ = (s[:, 0] * 0.5 + s[:, 2]).clamp(-0.4, 0.4)
        hover_targ = 0.55 * s[:, 0].abs()
        angle_todo = (angle_targ - s[:, 4]) * 0.5 - s[:, 5]
        hover_todo = (hover_targ - s[:, 1]) * 0.5 - s[:, 3] * 0.5
        contact = (s[:, 6] != 0) | (s[:, 7] != 0)
        angle_todo = torch.where(contact, torch.zeros_like(angle_todo), angle_todo)
        hover_todo = torch.where(contact, -s[:, 3] * 0.5, hover_todo)
        a = torch.zeros(len(s), dtype=torch.int64, device=x.device)
        a = torch.where(angle_todo > 0.05, torch.ones_like(a), a)
        a = torch.where(angle_todo < -0.05, torch.full_like(a, 3), a)
        a = torch.where((hover_todo > angle_todo.abs()) & (hover_todo > 0.05), torch.full_like(a, 2), a)
        return a

    def predict(self, x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.predict_best_action(torch.as_tensor(np.asarray(x, dtype=np.float32))).numpy()


def fqe_overrides(pairs: list[str]) -> dict:
    out = {}
    for p in pairs:
        k, _, v = p.partition("=")
        out[k] = json.loads(v) if v[:1] in "[{" or v.replace(".", "", 1).replace("e-", "", 1).lstrip("-").isdigit() \
            else v
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policies", default=",".join(POLICIES))
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="FQE_KEY=VALUE",
                   help="override an ope.fqe setting, e.g. n_steps=15000 or target_tau=0.005")
    args = p.parse_args()

    from rlformulate import load_config
    from rlformulate.data import sources
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.evaluation.ground_truth import rollout
    from rlformulate.formulation.spaces import offline_observations, projection_indices
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.policies.wrappers import EpsilonSoftPolicy, ProjectedPolicy
    from rlformulate.studies.state_space import plan_study
    from rlformulate.training.cql import fit_cql
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    torch.set_num_threads(1)
    quiet_d3rlpy_logs()

    def study(seed):
        cfg = load_config(QUICK_CONFIG, [f"seed={seed}", f"dataset.collect.seed={seed}"])
        path = sources.ensure_dataset(cfg.dataset, ROOT / "outputs/datasets", show_progress=False)
        dataset = sources.open_dataset(cfg.dataset, path)
        plan = plan_study(cfg, dataset)
        return cfg, dataset, plan, plan.reward.relabel(dataset)

    cfg, dataset, plan, rewards = study(args.seed)
    space = plan.spaces["S_orig"]
    union = offline_observations(plan.union, dataset.frame, cfg.seed)
    idx = projection_indices(space, plan.union)
    init = union[dataset.initial_rows()]
    logged = dataset.frame[dataset.schema.action].to_numpy()
    fqe_cfg = cfg.ope.fqe.model_validate({**cfg.ope.fqe.model_dump(), "compile": False, **fqe_overrides(args.sets)})
    g = cfg.ground_truth
    heur_logged = HeuristicPolicy(idx).predict(union)

    def cql_on(seed):
        c, d, _, r = (cfg, dataset, plan, rewards) if seed == args.seed else study(seed)
        return fit_cql(to_mdp_dataset(offline_observations(space, d.frame, c.seed), d, r), c.train_for("S_orig"),
                       c.gamma, c.seed)

    def make(name):  # (the policy on the union space for FQE, the same policy on S_orig for rollouts)
        if name == "heuristic":
            return ProjectedPolicy(HeuristicPolicy(np.arange(8)), idx), HeuristicPolicy(np.arange(8))
        if name.startswith("heuristic_eps"):
            eps = float(name.removeprefix("heuristic_eps"))
            return (EpsilonSoftPolicy(HeuristicPolicy(idx), 4, eps, seed=args.seed),
                    EpsilonSoftPolicy(HeuristicPolicy(np.arange(8)), 4, eps, seed=args.seed))
        cql = cql_on(args.seed if name == "cql" else args.seed + 100)
        return ProjectedPolicy(cql, idx), cql

    rows = []
    for name in [x for x in args.policies.split(",") if x]:
        t = time.perf_counter()
        fqe_policy, env_policy = make(name)
        gt = rollout(env_policy, space, g.env, g.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                     max_episode_steps=g.max_episode_steps, reward=plan.reward)
        with torch.no_grad():
            x = torch.as_tensor(union.astype(np.float32))
            if hasattr(fqe_policy, "target_action_probs"):
                probs = fqe_policy.target_action_probs(x).numpy()
                mismatch = 1.0 - float(probs[np.arange(len(logged)), logged].mean())
                greedy = fqe_policy.policy.impl.predict_best_action(x).numpy()
            else:
                greedy = fqe_policy.impl.predict_best_action(x).numpy()
                mismatch = float(np.mean(greedy != logged))
        vs_heur = float(np.mean(greedy != heur_logged))
        _, curve, fits = fit_fqe_ensemble(fqe_policy, union, dataset, rewards, fqe_cfg, cfg.gamma, cfg.seed, init)
        v0 = float(fits.mean())
        rows.append({"policy": name, "truth": gt.discounted_mean, "truth_se": gt.discounted_se,
                     "return": gt.return_mean, "v0": v0, "error": v0 - gt.discounted_mean, "mismatch": mismatch,
                     "greedy_vs_heuristic": vs_heur, "curve": [round(float(c), 2) for c in curve],
                     "v0_members": [round(float(v), 2) for v in fits.mean(axis=1)],
                     "wall_s": round(time.perf_counter() - t, 1)})
        r = rows[-1]
        print(f"{name}: truth {r['truth']:.2f} ± {r['truth_se']:.2f}, FQE {v0:.2f} (error {r['error']:+.2f}), "
              f"mismatch {mismatch:.2f}, greedy != heuristic {vs_heur:.2f}, curve {r['curve']}, {r['wall_s']:.0f} s",
              file=sys.stderr, flush=True)
    sets = " ".join(args.sets) or "the demo's"
    print(f"\nquick data seed {args.seed}, FQE settings: {sets} ({fqe_cfg.n_steps} steps, target update "
          f"{fqe_cfg.target_update_interval})")
    print("| policy | share of logged states: pi(s) != logged action | pi(s) != heuristic | truth (discounted) "
          "| FQE V(s0) | error |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['policy']} | {r['mismatch']:.2f} | {r['greedy_vs_heuristic']:.2f} | {r['truth']:.2f} ± "
              f"{r['truth_se']:.2f} | {r['v0']:.2f} | {r['error']:+.2f} |")
    print(json.dumps({"bench": "fqe_bias", "seed": args.seed, "sets": args.sets, "rows": rows}))


if __name__ == "__main__":
    main()
