"""Log a MATB-II data set: the paper's rule-based automation agent, with exploration, over simulated participants.

Each participant runs ``sessions_per_participant`` sessions of the configured schedule (by
default OL-UL-OL-NL-UL-NL-OL in 7.5-minute blocks, so every session covers the three workload
conditions). The logged action is ε-greedy over the rule-based agent, so the behaviour
policy's probability of every logged action is known exactly.

Output directory (built in a temporary sibling and renamed, so nothing is half-written):
``dataset.parquet`` (one row per 5 s decision), ``schema.json`` (feature groups ``task``,
``physio``, ``wl``; the r1/r2 reward components), ``collect.json`` (config and per-condition
summaries).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from rlformulate.config.collect import MATBCollectConfig

COMPONENT_PREFIX = "r."


def matb_schema_json() -> dict:
    from rlformulate.envs.matb import ACTION_SIZE, FEATURE_GROUPS, REWARD_COMPONENTS

    return {
        "features": {g: list(cols) for g, cols in FEATURE_GROUPS.items()},
        "reward_components": list(REWARD_COMPONENTS), "component_prefix": COMPONENT_PREFIX,
        "episode": "episode", "step": "step", "action": "action", "terminal": "terminal", "truncated": "truncated",
        "propensity": "behavior_prob", "behavior_policy": "behavior_policy", "action_size": ACTION_SIZE,
    }


def collect_matb(cfg: MATBCollectConfig, out_dir: Path, show_progress: bool = True) -> Path:
    """Run the sessions and write the logged table into ``out_dir``. Returns the parquet path."""
    from rlformulate.envs.matb import (
        ACTION_SIZE,
        FEATURES,
        REWARD_COMPONENTS,
        make_env,
        rule_based_action,
    )

    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([cfg.seed, 0xA7B])
    env = make_env()
    rows: list[dict] = []
    episode = 0
    n = cfg.participants * cfg.sessions_per_participant
    bar = tqdm(total=n, desc="MATB sessions", unit="session", disable=not show_progress)
    for pid in range(cfg.first_participant, cfg.first_participant + cfg.participants):
        for session in range(cfg.sessions_per_participant):
            obs, info = env.reset(seed=int(rng.integers(2**31)), options={
                "participant": pid, "schedule": list(cfg.schedule), "block_s": cfg.block_s})
            t = 0
            while True:
                greedy = rule_based_action(obs, threshold=cfg.threshold)
                explore = rng.random() < cfg.epsilon
                action = int(rng.integers(ACTION_SIZE)) if explore else greedy
                prob = cfg.epsilon / ACTION_SIZE + (1.0 - cfg.epsilon) * (action == greedy)
                next_obs, reward, terminated, truncated, info = env.step(action)
                comps = info["reward_components"]
                rows.append({
                    "episode": episode, "step": t, **dict(zip(FEATURES, map(float, obs))), "action": action,
                    "reward": float(reward), **{COMPONENT_PREFIX + c: float(comps[c]) for c in REWARD_COMPONENTS},
                    "terminal": bool(terminated), "truncated": bool(truncated and not terminated),
                    "behavior_policy": "rule_based", "behavior_epsilon": cfg.epsilon, "behavior_prob": prob,
                    "participant": pid, "condition": info.get("condition", ""),
                })
                obs, t = next_obs, t + 1
                if terminated or truncated:
                    break
            episode += 1
            bar.update(1)
    bar.close()
    env.close()
    frame = pd.DataFrame(rows)
    for col in FEATURES:
        frame[col] = frame[col].astype(np.float32)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    try:
        frame.to_parquet(tmp / "dataset.parquet", index=False)
        (tmp / "schema.json").write_text(json.dumps(matb_schema_json(), indent=2))
        summary = frame.groupby("condition")[["reward"]].agg(["mean", "count"]).round(3)
        (tmp / "collect.json").write_text(json.dumps({
            "config": cfg.model_dump(mode="json"), "n_episodes": episode, "n_steps": len(frame),
            "reward_by_condition": {c: {"mean": float(r[("reward", "mean")]), "steps": int(r[("reward", "count")])}
                                    for c, r in summary.iterrows()},
        }, indent=2))
        tmp.chmod(0o755)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir / "dataset.parquet"
