"""Online Double DQN on Lunar Lander, the source of the ``ddqn_avg``/``ddqn_best`` behaviours.

As in the paper, the behaviour policies are checkpoints of one online DDQN run: the
best-evaluating model (``ddqn_best``) and the model at a fixed early step
(``ddqn_avg``, the paper's episode-100 model).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import d3rlpy
import numpy as np
from d3rlpy.algos import DoubleDQNConfig, LinearDecayEpsilonGreedy
from d3rlpy.dataset import FIFOBuffer, ReplayBuffer
from d3rlpy.models.encoders import VectorEncoderFactory

from rlformulate.collect.config import CollectConfig
from rlformulate.collect.rollout import QPolicy, episode_seeds, run_episodes
from rlformulate.envs.lunarlander import make_env

__all__ = ["POLICY_FILES", "evaluate_greedy", "load_policy", "train_ddqn"]

#: Checkpoint file of each DDQN behaviour policy, relative to the output directory.
POLICY_FILES: dict[str, str] = {
    "ddqn_best": "policies/ddqn_best.d3",
    "ddqn_avg": "policies/ddqn_avg.d3",
}

# SeedSequence namespaces under cfg.seed (logging uses namespace 0).
_EVAL_NAMESPACE = 1
_TRAIN_NAMESPACE = 2


LOG = logging.getLogger("rlformulate")


def evaluate_greedy(
    algo: Any, cfg: CollectConfig, n_episodes: int
) -> tuple[float, float]:
    """Mean and sd of undiscounted greedy returns over ``n_episodes`` fixed eval seeds.

    The eval seeds are the same at every evaluation, so the curve compares models on
    the same starts; they never overlap the training or logging episodes.
    """
    seeds = episode_seeds(cfg.seed, _EVAL_NAMESPACE, n=n_episodes)
    logs = run_episodes(QPolicy(algo), 0.0, seeds, cfg.max_episode_steps)
    returns = np.array([log.episode_return for log in logs])
    return float(returns.mean()), float(returns.std(ddof=1)) if len(returns) > 1 else 0.0


def load_policy(path: Path) -> Any:
    """Loads a ``.d3`` checkpoint written by ``train_ddqn`` on CPU."""
    return d3rlpy.load_learnable(str(path), device=False)


def train_ddqn(cfg: CollectConfig, out_dir: Path, show_progress: bool = True) -> dict[str, Any]:
    """Trains d3rlpy DoubleDQN online and saves the behaviour checkpoints.

    Every ``ddqn.eval_interval_steps`` environment steps the greedy policy is evaluated
    on ``ddqn.eval_episodes`` seeded episodes; whenever that mean return is the best so
    far the model is saved as ``out_dir/policies/ddqn_best.d3``. The model at
    ``ddqn.avg_checkpoint_step`` is saved as ``ddqn_avg.d3`` (evaluated there too).
    Torch's thread count is left as the caller set it; torch, numpy and Python are
    seeded from ``cfg.seed`` via ``d3rlpy.seed``.

    Returns:
        ``{"eval_curve": [{"step", "return_mean", "return_sd"}], "checkpoints":
        {name: {"path", "step", "return_mean", "return_sd"}}, "fit_seconds",
        "eval_seconds", "fit_steps_per_s"}`` with paths relative to ``out_dir``.
    """
    if cfg.ddqn is None:
        raise ValueError("train_ddqn needs cfg.ddqn; add a 'ddqn:' section to the config")
    d = cfg.ddqn
    d3rlpy.seed(cfg.seed)
    train_seed = int(np.random.SeedSequence(cfg.seed, spawn_key=(_TRAIN_NAMESPACE,)).generate_state(1)[0])
    env = make_env(seed=train_seed, max_episode_steps=cfg.max_episode_steps)
    env.reset(seed=train_seed)  # later env.reset() calls inside fit_online continue this stream

    algo = DoubleDQNConfig(
        learning_rate=d.learning_rate,
        batch_size=d.batch_size,
        gamma=d.gamma,
        target_update_interval=d.target_update_interval,
        encoder_factory=VectorEncoderFactory(hidden_units=list(d.hidden_units)),
    ).create(device=False)
    buffer = ReplayBuffer(FIFOBuffer(d.buffer_size), env=env)
    explorer = LinearDecayEpsilonGreedy(
        start_epsilon=d.explore_start, end_epsilon=d.explore_end, duration=d.explore_decay_steps
    )

    policies_dir = Path(out_dir) / "policies"
    policies_dir.mkdir(parents=True, exist_ok=True)
    curve: list[dict[str, float | int]] = []
    checkpoints: dict[str, dict[str, Any]] = {}
    eval_seconds = 0.0

    def save(name: str, step: int, mean: float, sd: float) -> None:
        algo.save(str(Path(out_dir) / POLICY_FILES[name]))
        checkpoints[name] = {"path": POLICY_FILES[name], "step": step, "return_mean": mean, "return_sd": sd}

    def callback(algo_: Any, epoch: int, total_step: int) -> None:
        # fit_online calls this after every environment step.
        nonlocal eval_seconds
        is_eval = total_step % d.eval_interval_steps == 0
        is_avg = total_step == d.avg_checkpoint_step
        if not (is_eval or is_avg):
            return
        t0 = time.perf_counter()
        mean, sd = evaluate_greedy(algo_, cfg, d.eval_episodes)
        if is_eval:
            curve.append({"step": total_step, "return_mean": mean, "return_sd": sd})
            LOG.info("DDQN step %d/%d: greedy eval return %.1f (sd %.1f)", total_step, d.n_steps, mean, sd)
            best = checkpoints.get("ddqn_best")
            if best is None or mean > best["return_mean"]:
                save("ddqn_best", total_step, mean, sd)
        if is_avg:
            save("ddqn_avg", total_step, mean, sd)
        eval_seconds += time.perf_counter() - t0

    t_start = time.perf_counter()
    algo.fit_online(
        env,
        buffer=buffer,
        explorer=explorer,
        n_steps=d.n_steps,
        n_steps_per_epoch=d.n_steps_per_epoch,
        update_start_step=d.update_start_step,
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
        show_progress=show_progress,
        callback=callback,
    )
    fit_seconds = time.perf_counter() - t_start - eval_seconds
    env.close()
    missing = sorted(set(POLICY_FILES) - set(checkpoints))
    if missing:  # the config validators make this unreachable
        raise RuntimeError(f"DDQN training saved no checkpoint for {missing}")
    return {
        "eval_curve": curve,
        "checkpoints": checkpoints,
        "fit_seconds": fit_seconds,
        "eval_seconds": eval_seconds,
        "fit_steps_per_s": d.n_steps / fit_seconds if fit_seconds > 0 else None,
    }
