"""FQE's levers on the paper-scale OPE-quality data, against the truth an earlier study measured.

Reuses a finished ``configs/lunarlander/ope_quality.yaml`` run: its stored dataset, its DDQN checkpoints,
its trained CQL policies (``<study>/policies``) and each policy's discounted ground truth
(``<study>/result.json``, 50 greedy rollouts). Only FQE is fitted again (greedy target, or the uniform
policy's expected target), once per lever and policy, with ``ope.fqe`` changed by ``--set``. Nothing is
trained but FQE and nothing is rolled out, so a lever costs one FQE fit per policy.

Per policy: V(s0) [95% CI], its drift over the last 3 epochs (the convergence check), the error against
the truth; then DOPE's metrics over the policies given (Spearman, normalized regret@1, MAE, mean relative
error, interval coverage).

    OMP_NUM_THREADS=1 python bench/fqe_paper_scale.py --study /work/scratch/ppq/lunarlander-ope-quality \\
        --datasets /work/scratch/ppq/datasets --policies random,ddqn_avg --set loss=squared --set layer_norm=true

``--reward-scale c`` fits on rewards times c and divides the values back by c.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/lunarlander/ope_quality.yaml"


def pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", type=Path, required=True, help="a finished ope_quality study directory")
    p.add_argument("--datasets", type=Path, required=True, help="the directory holding its stored dataset")
    p.add_argument("--policies", default="", help="comma-separated policy names (default: all in result.json)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override of ope.fqe")
    p.add_argument("--reward-scale", type=float, default=1.0)
    p.add_argument("--label", default="")
    args = p.parse_args()

    import torch

    from rlformulate import load_config
    from rlformulate.config.load import ConfigError
    from rlformulate.data import sources
    from rlformulate.formulation.spaces import offline_observations
    from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
    from rlformulate.ope.fqe.convergence import fqe_convergence
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.ope.quality import normalized_regret_at_k as normalized_regret
    from rlformulate.ope.quality import spearman
    from rlformulate.policies.references import PolicyHandle, load_policy, policy_index
    from rlformulate.policies.wrappers import ProjectedPolicy
    from rlformulate.studies.ope_quality.evaluate import resolve_policy
    from rlformulate.studies.ope_quality.plan import plan_quality_study
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    torch.set_num_threads(1)
    quiet_d3rlpy_logs()
    result = json.loads((args.study / "result.json").read_text())
    truth = {c["name"]: c["ground_truth"]["discounted_mean"] for c in result["candidates"] if c.get("ground_truth")}
    handles = {c["name"]: c["policy"] for c in result["candidates"] if c.get("policy", {}).get("kind") == "train"}
    names = [n for n in args.policies.split(",") if n] or list(truth)
    try:  # the CLI's own --set parsing and validation, on ope.fqe
        cfg = load_config(CONFIG, [f"ope.fqe.{pair}" for pair in args.set])
    except ConfigError as exc:  # names the field
        print(f"--set: {exc}", file=sys.stderr)
        return 2
    fqe_cfg = cfg.ope.fqe
    path = sources.ensure_dataset(cfg.dataset, args.datasets, show_progress=False)
    dataset = sources.open_dataset(cfg.dataset, path)
    plan = plan_quality_study(cfg, dataset)
    rewards = plan.reward.relabel(dataset) * args.reward_scale
    obs = offline_observations(plan.space, dataset.frame, cfg.seed)
    init = obs[dataset.initial_rows()]
    rows = []
    for name in names:
        recorded = handles.get(name)  # a trained policy: the one the truth was measured on, never retrained
        handle = PolicyHandle.from_dict(recorded) if recorded else resolve_policy(cfg, name, dataset, plan, args.study)
        policy = ProjectedPolicy(load_policy(handle, cfg.seed), policy_index(handle, plan.space))
        t = time.perf_counter()
        _, curve, fits = fit_fqe_ensemble(policy, obs, dataset, rewards, fqe_cfg, cfg.gamma, cfg.seed, init)
        fits, curve = fits / args.reward_scale, np.asarray(curve) / args.reward_scale
        est = bootstrap_ensemble_mean(fits, 2000, 0.95, seed=cfg.seed)
        conv = fqe_convergence(list(curve), fqe_cfg.convergence_window, fqe_cfg.convergence_tolerance)
        tr = truth[name]
        rows.append({"policy": name, "v0": est.value, "ci": [est.ci_low, est.ci_high], "truth": tr,
                     "drift": conv["drift"], "error": est.value - tr, "rel_error": abs(est.value - tr) / max(abs(tr), 1.0),
                     "covers": bool(est.ci_low <= tr <= est.ci_high), "wall_s": time.perf_counter() - t,
                     "curve": [round(float(v), 2) for v in curve]})
        r = rows[-1]
        print(f"{name}: V(s0) {r['v0']:.2f} [{est.ci_low:.2f}, {est.ci_high:.2f}] truth {tr:.2f}, drift "
              f"{pct(r['drift'])}, error {r['error']:+.2f}, {r['wall_s']:.0f} s; curve {r['curve']}",
              file=sys.stderr, flush=True)
    label = args.label or (" ".join(args.set) + (f" reward x{args.reward_scale:g}" if args.reward_scale != 1 else ""))
    print(f"\nFQE {label or '(as configured)'}: {fqe_cfg.n_steps} steps")
    print("| policy | truth | V(s0) [95% CI] | drift | error | rel. error | CI holds truth | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['policy']} | {r['truth']:.2f} | {r['v0']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}] | "
              f"{pct(r['drift'])} | {r['error']:+.2f} | {100 * r['rel_error']:.0f}% | "
              f"{'yes' if r['covers'] else 'no'} | {r['wall_s']:.0f} |")
    summary = {}
    if len(rows) >= 2:
        v, t = np.array([r["v0"] for r in rows]), np.array([r["truth"] for r in rows])
        summary = {"spearman": spearman(v, t), "regret@1": normalized_regret(v, t),
                   "mae": float(np.mean(np.abs(v - t))), "mre": float(np.mean([r["rel_error"] for r in rows])),
                   "coverage": sum(r["covers"] for r in rows), "n": len(rows)}
        print(f"Spearman {summary['spearman']:.3f}, normalized regret@1 {summary['regret@1']:.3f}, MAE "
              f"{summary['mae']:.2f}, MRE {100 * summary['mre']:.1f}%, coverage {summary['coverage']}/{len(rows)}")
    print(json.dumps({"bench": "fqe_paper_scale", "label": label, "fqe": fqe_cfg.model_dump(), "rows": rows,
                      "summary": summary}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
