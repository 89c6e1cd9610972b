"""Log a Lunar Lander data set: one parquet row per step, plus its schema and a record.

Output directory layout::

    dataset.parquet   one row per step (see DATASET_SCHEMA)
    schema.json       column roles (features, reward components, propensity, ...)
    collect.json      config, DDQN eval curve, per-behaviour return summary
    policies/*.d3     DDQN checkpoints (when a ddqn_* behaviour is used)

Everything is built in a temporary sibling directory and renamed into place at the
end, so a failure leaves no half-written output behind.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm.auto import tqdm

from rlformulate.collect.ddqn import POLICY_FILES, load_policy, train_ddqn
from rlformulate.collect.rollout import (
    EpisodeLog,
    GreedyPolicy,
    HeuristicPolicy,
    QPolicy,
    UniformPolicy,
    episode_seeds,
    run_episodes,
)
from rlformulate.config.collect import CollectConfig
from rlformulate.envs.lunarlander import ACTION_SIZE, FEATURES, REWARD_COMPONENTS

__all__ = ["COMPONENT_PREFIX", "DATASET_SCHEMA", "collect_lunarlander", "dataset_schema_json"]

COMPONENT_PREFIX = "r."
_LOG_NAMESPACE = 0  # SeedSequence namespace of logged episodes under cfg.seed

#: Arrow schema of ``dataset.parquet``.
DATASET_SCHEMA = pa.schema(
    [
        pa.field("episode", pa.int64()),  # unique over the data set, 0..N-1
        pa.field("step", pa.int64()),  # 0-based within the episode
        *[pa.field(name, pa.float32()) for name in FEATURES],  # observation before the action
        pa.field("action", pa.int64()),
        pa.field("reward", pa.float64()),  # env reward == sum of the components
        *[pa.field(COMPONENT_PREFIX + name, pa.float64()) for name in REWARD_COMPONENTS],
        pa.field("terminal", pa.bool_()),  # the episode terminated after this step
        pa.field("truncated", pa.bool_()),  # the time limit ended it after this step
        pa.field("behavior_policy", pa.string()),
        pa.field("behavior_epsilon", pa.float64()),
        pa.field("behavior_prob", pa.float64()),  # P(action | obs) under the behaviour
    ]
)


def dataset_schema_json() -> dict[str, Any]:
    """Contents of ``schema.json``: which column plays which role."""
    return {
        "features": {"state": list(FEATURES)},
        "reward_components": list(REWARD_COMPONENTS),
        "component_prefix": COMPONENT_PREFIX,
        "episode": "episode",
        "step": "step",
        "action": "action",
        "terminal": "terminal",
        "truncated": "truncated",
        "propensity": "behavior_prob",
        "behavior_policy": "behavior_policy",
        "action_size": ACTION_SIZE,
    }


def _episodes_table(
    logs: list[EpisodeLog], first_episode: int, policy: str, epsilon: float
) -> pa.Table:
    lengths = np.array([log.length for log in logs], dtype=np.int64)
    n = int(lengths.sum())
    obs = np.concatenate([log.observations for log in logs]).astype(np.float32)
    comps = np.concatenate([log.components for log in logs])
    terminal = np.zeros(n, dtype=bool)
    truncated = np.zeros(n, dtype=bool)
    last = np.cumsum(lengths) - 1
    terminal[last] = [log.terminated for log in logs]
    truncated[last] = [log.truncated for log in logs]
    columns: dict[str, Any] = {
        "episode": np.repeat(np.arange(first_episode, first_episode + len(logs), dtype=np.int64), lengths),
        "step": np.concatenate([np.arange(k, dtype=np.int64) for k in lengths]),
        **{name: obs[:, j] for j, name in enumerate(FEATURES)},
        "action": np.concatenate([log.actions for log in logs]),
        "reward": np.concatenate([log.rewards for log in logs]),
        **{COMPONENT_PREFIX + name: comps[:, j] for j, name in enumerate(REWARD_COMPONENTS)},
        "terminal": terminal,
        "truncated": truncated,
        "behavior_policy": pa.array([policy] * n, pa.string()),
        "behavior_epsilon": np.full(n, epsilon, dtype=np.float64),
        "behavior_prob": np.concatenate([log.probs for log in logs]),
    }
    return pa.table(columns, schema=DATASET_SCHEMA)


def _return_summary(logs: list[EpisodeLog]) -> dict[str, Any]:
    returns = np.array([log.episode_return for log in logs])
    return {
        "episodes": len(logs),
        "steps": int(sum(log.length for log in logs)),
        "return_mean": float(returns.mean()),
        "return_sd": float(returns.std(ddof=1)) if len(returns) > 1 else None,
        "terminated": int(sum(log.terminated for log in logs)),
        "truncated": int(sum(log.truncated for log in logs)),
    }


def _install(tmp: Path, out_dir: Path, overwrite: bool) -> None:
    """Renames ``tmp`` to ``out_dir``; an old ``out_dir`` is removed only after success."""
    if out_dir.exists() and any(out_dir.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{out_dir} exists and is not empty; pass overwrite=True or pick a new directory")
        old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
        os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        shutil.rmtree(old)
    else:
        os.replace(tmp, out_dir)  # an empty out_dir is replaced atomically


def collect_lunarlander(
    cfg: CollectConfig,
    out_dir: Path,
    show_progress: bool = True,
    overwrite: bool = False,
) -> Path:
    """Trains DDQN if a behaviour needs it, then logs every behaviour's episodes.

    Episodes are numbered in config order (behaviour by behaviour) and each is seeded
    from ``cfg.seed``, its behaviour's index and its own index, so the same config
    gives identical data.

    Args:
        cfg: What to log.
        out_dir: Output directory (created; must not exist with content unless
            ``overwrite``).
        show_progress: Show tqdm bars for DDQN training and for logged episodes.
        overwrite: Replace an existing non-empty ``out_dir`` once the new one is complete.

    Returns:
        ``out_dir``.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()) and not overwrite:
        raise FileExistsError(f"{out_dir} exists and is not empty; pass overwrite=True or pick a new directory")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    tmp.chmod(0o755)  # mkdtemp makes it private; the result is an ordinary directory
    try:
        ddqn_record = train_ddqn(cfg, tmp, show_progress=show_progress) if cfg.needs_ddqn else None
        total = sum(b.episodes for b in cfg.behavior)
        bar = tqdm(total=total, desc="logging episodes", unit="ep", disable=not show_progress)
        tables: list[pa.Table] = []
        summaries: list[dict[str, Any]] = []
        first_episode = 0
        with bar:
            for b_index, spec in enumerate(cfg.behavior):
                policy: GreedyPolicy
                if spec.policy in POLICY_FILES:
                    saved = ddqn_record["checkpoints"][spec.policy]
                    policy = QPolicy(load_policy(tmp / saved["path"], saved["sha256"]))
                elif spec.policy == "heuristic":
                    policy = HeuristicPolicy()
                else:
                    policy = UniformPolicy()
                seeds = episode_seeds(cfg.seed, _LOG_NAMESPACE, b_index, n=spec.episodes)
                logs = run_episodes(
                    policy,
                    spec.epsilon,
                    seeds,
                    cfg.max_episode_steps,
                    on_episode_end=lambda _log: bar.update(1),
                )
                tables.append(_episodes_table(logs, first_episode, spec.policy, spec.epsilon))
                summaries.append({"policy": spec.policy, "epsilon": spec.epsilon,
                                  "first_episode": first_episode, **_return_summary(logs)})
                first_episode += len(logs)
        pq.write_table(pa.concat_tables(tables), tmp / "dataset.parquet")
        (tmp / "schema.json").write_text(json.dumps(dataset_schema_json(), indent=2) + "\n")
        record = {
            "config": cfg.model_dump(mode="json"),
            "ddqn": ddqn_record,
            "behaviors": summaries,
            "n_episodes": first_episode,
            "n_steps": int(sum(s["steps"] for s in summaries)),
        }
        (tmp / "collect.json").write_text(json.dumps(record, indent=2) + "\n")
        _install(tmp, out_dir, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
