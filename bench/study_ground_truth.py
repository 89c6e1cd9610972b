"""A finished state-space study's saved policies, rolled out again on more ground-truth episodes.

The study measures each candidate's ground truth on ``ground_truth.episodes`` episodes (27 for
``configs/matb/state_space.yaml``); whether two candidates' truths are told apart depends on that
count. This re-rolls the policies the study saved (``result.json``'s ``policy_dir``; the random
baseline as the study drew it) on ``--episodes`` episodes with the study's env, reward, gamma and
seeds, so the first ``ground_truth.episodes`` are the study's own, and prints each candidate's
discounted truth (se) beside the study's and the difference between neighbours in SEs.

    python bench/study_ground_truth.py OUTPUT_DIR/STUDY/result.json [--episodes 76] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import rlformulate.envs  # noqa: F401  (registers rlformulate/MATB-v0)
from rlformulate.data.table import load_dataset
from rlformulate.evaluation.ground_truth import rollout
from rlformulate.policies.wrappers import RandomPolicy
from rlformulate.studies.state_space.config import StudyConfig
from rlformulate.studies.state_space.evaluate import is_baseline
from rlformulate.studies.state_space.plan import plan_study
from rlformulate.tracking.registry import load_checked_policy


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result", help="a state-space study's result.json")
    ap.add_argument("--episodes", type=int, default=76)
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    if args.episodes < 2:
        ap.error(f"--episodes: {args.episodes}; a standard error needs at least 2 episodes")
    try:
        res = json.loads(Path(args.result).read_text())
    except (OSError, ValueError) as e:
        print(f"{args.result}: cannot read a result.json ({e})", file=sys.stderr)
        return 2
    if res.get("kind") != "state_space":
        print(f"{args.result}: kind {res.get('kind')!r}, not a state_space study", file=sys.stderr)
        return 2
    cfg = StudyConfig.model_validate(res["config"])
    g = cfg.ground_truth
    dataset = load_dataset(res["dataset"]["path"])
    plan = plan_study(cfg, dataset)
    rows, started = [], time.perf_counter()
    for cand in res["candidates"]:
        name = cand["name"]
        if cand["status"] != "finished":
            continue
        algo = (RandomPolicy(dataset.schema.action_size, cfg.seed) if is_baseline(cfg, name)
                else load_checked_policy(cand["policy_dir"])[1])
        gt = rollout(algo, plan.spaces[name], g.env, args.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                     max_episode_steps=g.max_episode_steps, reward=plan.reward)
        study = cand["ground_truth"] or {}
        rows.append({"candidate": name, "discounted_mean": gt.discounted_mean, "discounted_se": gt.discounted_se,
                     "study_discounted_mean": study.get("discounted_mean"), "study_discounted_se": study.get("discounted_se"),
                     "study_episodes": study.get("episodes")})
        print(f"{name}: {gt.discounted_mean:.2f} ({gt.discounted_se:.2f}) over {args.episodes} episodes", flush=True)
    rows.sort(key=lambda r: -r["discounted_mean"])
    print(f"\n| rank | candidate | GT discounted (se), {args.episodes} episodes | the study's (se) | "
          "gap to the next, in SE |")
    print("|---|---|---|---|---|")
    for i, r in enumerate(rows):
        nxt = rows[i + 1] if i + 1 < len(rows) else None
        gap = ((r["discounted_mean"] - nxt["discounted_mean"]) / math.hypot(r["discounted_se"], nxt["discounted_se"])
               if nxt else math.nan)
        r["gap_se"] = gap
        study = (f"{r['study_discounted_mean']:.2f} ({r['study_discounted_se']:.2f})"
                 if r["study_discounted_mean"] is not None else "-")
        print(f"| {i + 1} | {r['candidate']} | {r['discounted_mean']:.2f} ({r['discounted_se']:.2f}) | {study} | "
              f"{'' if nxt is None else f'{gap:.2f}'} |")
    print(f"\n{len(rows)} candidates x {args.episodes} episodes in {time.perf_counter() - started:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"result": args.result, "episodes": args.episodes, "candidates": rows},
                                              indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
