"""Where FQE is wrong: its Q(s, pi(s)) along each policy's true rollouts, against the realised return-to-go, by
how far each visited state lies from the logged data.

Quick Lunar Lander data (``configs/lunarlander/state_space.quick.yaml``, ``--seed``). For each policy
(``cql``: the study's CQL on S_orig; ``heuristic``: gymnasium's heuristic, the controller that logged
most of the data) one FQE is fitted on the data exactly as ``bench/fqe_bias.py`` fits it (the demo's
settings unless ``--set`` changes them; S_orig's columns, so that a rollout's states can be scored).
The policy is then rolled out on the ground truth's episodes (the study's seeds, so the mean
discounted return from the first state is the study's truth), and at every visited state s_t:

- G_t, the discounted return-to-go actually received, and FQE's Q(s_t, pi(s_t)), its estimate of it;
- the state's distance to the data: the mean Euclidean distance to its 10 nearest logged states, in
  the logged states' standard units. For scale, the logged states' own distance to their 10 nearest
  other logged states (its 90th percentile is the ``covered`` threshold).

Printed per policy: V(s0) against the truth, how its episodes end, the share of visited states beyond
the covered threshold, and the mean error Q - G in five distance bins (quintiles of the visited states)
and on either side of the threshold. ``--plot PATH`` draws the error against the distance.

Action coverage, for a policy other than the heuristic: at the logged states where its action is not the
heuristic's, the share of the 50 nearest logged states whose logged action is the policy's (against the
same share where the two agree).

    OMP_NUM_THREADS=1 python bench/fqe_along_rollouts.py [--seed 0] [--policies cql,heuristic] [--set loss=squared]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fqe_bias import QUICK_CONFIG, ROOT, HeuristicPolicy, fqe_overrides

NEIGHBOURS = 10


def signed(value) -> str:
    return "—" if value is None else f"{value:+.2f}"


def rollouts(policy, cfg, reward):
    """Each ground-truth episode's visited states (T, 8) and return-to-go (T,), and how it ended."""
    from rlformulate.envs.lunarlander import make_env

    g = cfg.ground_truth
    out = []
    for k in range(g.episodes):
        env = make_env(max_episode_steps=g.max_episode_steps)
        s, _ = env.reset(seed=g.seed + k)
        states, rewards, terminated, truncated = [], [], False, False
        while not (terminated or truncated):
            states.append(np.asarray(s, dtype=np.float32))
            s, r, terminated, truncated, info = env.step(int(policy.predict(states[-1][None])[0]))
            rewards.append(reward.of_components(info["reward_components"]) if reward is not None else r)
        to_go = np.zeros(len(rewards))
        acc = 0.0
        for t in range(len(rewards) - 1, -1, -1):
            acc = rewards[t] + cfg.gamma * acc
            to_go[t] = acc
        end = "timeout" if truncated else "landed" if rewards[-1] >= 100 else "crashed" if rewards[-1] <= -100 \
            else "other"
        out.append((np.stack(states), to_go, end))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policies", default="cql,heuristic")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="FQE_KEY=VALUE")
    p.add_argument("--plot", type=Path, default=None)
    args = p.parse_args()

    from sklearn.neighbors import NearestNeighbors

    from rlformulate import load_config
    from rlformulate.data import sources
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.formulation.spaces import offline_observations
    from rlformulate.ope.fqe.fit import fit_fqe
    from rlformulate.policies.wrappers import ProjectedPolicy
    from rlformulate.studies.state_space import plan_study
    from rlformulate.training.cql import fit_cql
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    torch.set_num_threads(1)
    quiet_d3rlpy_logs()
    cfg = load_config(QUICK_CONFIG, [f"seed={args.seed}", f"dataset.collect.seed={args.seed}"])
    dataset = sources.open_dataset(cfg.dataset, sources.ensure_dataset(cfg.dataset, ROOT / "outputs/datasets",
                                                                       show_progress=False))
    plan = plan_study(cfg, dataset)
    space, rewards = plan.spaces["S_orig"], plan.reward.relabel(dataset)
    obs = offline_observations(space, dataset.frame, cfg.seed).astype(np.float32)
    mdp = to_mdp_dataset(obs, dataset, rewards)
    init = obs[dataset.initial_rows()]
    fqe_cfg = cfg.ope.fqe.model_validate({**cfg.ope.fqe.model_dump(), "compile": False, **fqe_overrides(args.sets)})

    mean, std = obs.mean(axis=0), obs.std(axis=0) + 1e-8
    knn = NearestNeighbors(n_neighbors=NEIGHBOURS + 1).fit((obs - mean) / std)
    sample = np.random.default_rng(args.seed).choice(len(obs), min(3000, len(obs)), replace=False)
    own = knn.kneighbors((obs[sample] - mean) / std)[0][:, 1:].mean(axis=1)  # without the state itself
    covered = float(np.quantile(own, 0.9))

    def distance(states):
        return knn.kneighbors((states - mean) / std, n_neighbors=NEIGHBOURS)[0].mean(axis=1)

    logged = dataset.frame[dataset.schema.action].to_numpy()
    heuristic_actions = HeuristicPolicy(np.arange(8)).predict(obs)

    def action_coverage(actions):  # at deviating / agreeing logged states: share of 50 neighbours that logged pi's action
        out = {}
        for key, where in (("deviating", actions != heuristic_actions), ("agreeing", actions == heuristic_actions)):
            rows = np.flatnonzero(where)
            rows = np.random.default_rng(args.seed).choice(rows, min(2000, len(rows)), replace=False)
            nb = knn.kneighbors((obs[rows] - mean) / std, n_neighbors=51)[1][:, 1:]
            share = (logged[nb] == actions[rows, None]).mean(axis=1)
            out[key] = {"states": float(where.mean()), "mean": float(share.mean()), "median": float(np.median(share)),
                        "below_2pct": float((share < 0.02).mean())}
        return out

    rows, points = [], {}
    for name in [x for x in args.policies.split(",") if x]:
        t = time.perf_counter()
        if name == "heuristic":
            policy = HeuristicPolicy(np.arange(8))
        elif name == "cql":
            policy = fit_cql(mdp, cfg.train_for("S_orig"), cfg.gamma, cfg.seed)
        else:
            raise SystemExit(f"--policies: unknown policy {name!r} (cql, heuristic)")
        fqe, _ = fit_fqe(ProjectedPolicy(policy, np.arange(8)), mdp, fqe_cfg, cfg.gamma, cfg.seed, init)
        eps = rollouts(policy, cfg, plan.reward)
        states = np.concatenate([e[0] for e in eps])
        to_go = np.concatenate([e[1] for e in eps])
        q = np.asarray(fqe.predict_value(states, policy.predict(states)), dtype=np.float64).reshape(-1)
        d, err = distance(states), q - to_go
        coverage = None if name == "heuristic" else action_coverage(policy.predict(obs))
        first = np.cumsum([0] + [len(e[1]) for e in eps[:-1]])
        edges = np.quantile(d, np.linspace(0, 1, 6))
        bins = [{"lo": float(lo), "hi": float(hi), "n": int(m.sum()), "error": float(err[m].mean()),
                 "to_go": float(to_go[m].mean())}
                for lo, hi in itertools.pairwise(edges) for m in [(d >= lo) & (d <= hi)]]
        ends = {e: sum(x[2] == e for x in eps) for e in ("landed", "crashed", "timeout", "other")}
        rows.append({"policy": name, "truth": float(to_go[first].mean()), "v0": float(q[first].mean()),
                     "ends": {k: v for k, v in ends.items() if v}, "mean_length": float(len(to_go) / len(eps)),
                     "uncovered_share": float((d > covered).mean()),
                     "error_covered": float(err[d <= covered].mean()) if (d <= covered).any() else None,
                     "error_uncovered": float(err[d > covered].mean()) if (d > covered).any() else None,
                     "action_coverage": coverage, "bins": bins, "wall_s": round(time.perf_counter() - t, 1)})
        points[name] = (d, err)
        r = rows[-1]
        print(f"{name}: V(s0) {r['v0']:.2f} vs truth {r['truth']:.2f}; {r['ends']}, mean length "
              f"{r['mean_length']:.0f}; {r['wall_s']:.0f} s", file=sys.stderr, flush=True)

    sets = " ".join(args.sets) or "the demo's"
    print(f"\nquick data seed {args.seed}, FQE settings: {sets}; logged states' own {NEIGHBOURS}-NN distance: "
          f"median {np.median(own):.2f}, 90th percentile {covered:.2f} (the covered threshold)")
    print("| policy | truth | FQE V(s0) | episodes | visited states beyond the threshold | error Q - G, covered "
          "| error, beyond | error by distance quintile (distance range: error) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        ends = ", ".join(f"{v} {k}" for k, v in r["ends"].items())
        q = "; ".join(f"{b['lo']:.2f}–{b['hi']:.2f}: {b['error']:+.1f}" for b in r["bins"])
        print(f"| {r['policy']} | {r['truth']:.2f} | {r['v0']:.2f} | {ends} (mean length {r['mean_length']:.0f}) "
              f"| {r['uncovered_share']:.0%} | {signed(r['error_covered'])} | {signed(r['error_uncovered'])} | {q} |")
    for r in rows:
        if r["action_coverage"]:
            dev, agree = r["action_coverage"]["deviating"], r["action_coverage"]["agreeing"]
            print(f"{r['policy']}: at the {dev['states']:.0%} of logged states where its action is not the heuristic's, "
                  f"{dev['mean']:.0%} of the 50 nearest logged states took it (median {dev['median']:.0%}; under 2% at "
                  f"{dev['below_2pct']:.1%} of them); where they agree, {agree['mean']:.0%}")
    print(json.dumps({"bench": "fqe_along_rollouts", "seed": args.seed, "sets": args.sets, "covered": covered,
                      "rows": rows}))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        for name, (d, err) in points.items():
            order = np.argsort(d)
            window = max(1, len(d) // 40)
            smooth = np.convolve(err[order], np.ones(window) / window, mode="valid")
            ax.plot(d[order][window - 1:], smooth, label=f"{name} (running mean of {window})")
        ax.axvline(covered, color="grey", ls="--", lw=1, label="logged states' own 90th percentile")
        ax.axhline(0, color="black", lw=0.5)
        ax.set_xlabel(f"distance of the visited state to its {NEIGHBOURS} nearest logged states (standard units)")
        ax.set_ylabel("FQE's Q(s, π(s)) − return-to-go")
        ax.set_title(f"FQE along the true rollouts, quick data seed {args.seed} ({sets})")
        ax.legend(fontsize=8)
        fig.tight_layout()
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=110)


if __name__ == "__main__":
    main()
