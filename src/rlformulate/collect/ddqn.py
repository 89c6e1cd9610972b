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
import gymnasium
import numpy as np
from d3rlpy.algos import DoubleDQNConfig, LinearDecayEpsilonGreedy
from d3rlpy.dataset import FIFOBuffer, ReplayBuffer
from d3rlpy.models.encoders import VectorEncoderFactory

from rlformulate.collect.rollout import QPolicy, episode_seeds, run_episodes
from rlformulate.config.collect import POLICY_FILES, CollectConfig
from rlformulate.envs.lunarlander import make_env
from rlformulate.files import file_sha256
from rlformulate.training.fast.online import fit_online_fast

__all__ = ["POLICY_FILES", "evaluate_greedy", "load_policy", "train_ddqn"]

# SeedSequence namespaces under cfg.seed (logging uses namespace 0).
_EVAL_NAMESPACE = 1
_TRAIN_NAMESPACE = 2
_HOLDOUT_NAMESPACE = 3


LOG = logging.getLogger("rlformulate")


def evaluate_greedy(
    algo: Any, cfg: CollectConfig, n_episodes: int, namespace: int = _EVAL_NAMESPACE
) -> tuple[float, float]:
    """Mean and sd of undiscounted greedy returns over ``n_episodes`` fixed eval seeds.

    The eval seeds are the same at every evaluation, so the curve compares models on
    the same starts; they never overlap the training or logging episodes. ``namespace``
    picks another fixed set (the best checkpoint's hold-out evaluation).
    """
    seeds = episode_seeds(cfg.seed, namespace, n=n_episodes)
    logs = run_episodes(QPolicy(algo), 0.0, seeds, cfg.max_episode_steps)
    returns = np.array([log.episode_return for log in logs])
    return float(returns.mean()), float(returns.std(ddof=1)) if len(returns) > 1 else 0.0


def load_policy(path: Path, sha256: str | None = None) -> Any:
    """Loads a ``.d3`` checkpoint written by ``train_ddqn`` on CPU.

    ``.d3`` files are pickles: with ``sha256`` (what ``train_ddqn`` recorded when it saved the
    file) a file that has changed since is refused (ValueError) before it is unpickled.
    """
    if sha256 is not None and (actual := file_sha256(path)) != sha256:
        raise ValueError(f"DDQN checkpoint {path} has {actual}, but {sha256} was recorded when it was saved; "
                         f"policy files are pickles, so a changed one is not loaded")
    return d3rlpy.load_learnable(str(path), device=False)


def train_ddqn(cfg: CollectConfig, out_dir: Path, show_progress: bool = True) -> dict[str, Any]:
    """Trains d3rlpy DoubleDQN online and saves the behaviour checkpoints.

    ``ddqn.trainer`` picks the loop: ``fast`` (the default; ``rlformulate.training.fast.fit_online_fast``:
    d3rlpy's update, ``ddqn.n_envs`` envs in lockstep, a tensor replay, the compiled loss) or
    ``d3rlpy`` (stock ``fit_online``). Either way there is one gradient step per environment step.

    Every ``ddqn.eval_interval_steps`` environment steps the greedy policy is evaluated
    on ``ddqn.eval_episodes`` seeded episodes; whenever that mean return is the best so
    far the model is saved as ``out_dir/policies/ddqn_best.d3``. The model at
    ``ddqn.avg_checkpoint_step`` is saved as ``ddqn_avg.d3`` (evaluated there too). The best
    checkpoint is then evaluated again on ``ddqn.eval_episodes`` fresh seeds
    (``holdout_return_mean``): its own evaluation was the best of many, so it is biased upwards.
    Torch's thread count is left as the caller set it; torch, numpy and Python are
    seeded from ``cfg.seed`` via ``d3rlpy.seed``.

    Returns:
        ``{"trainer", "eval_curve": [{"step", "return_mean", "return_sd"}], "checkpoints":
        {name: {"path", "step", "return_mean", "return_sd"}}, "fit_seconds", "eval_seconds",
        "fit_steps_per_s"}`` with paths relative to ``out_dir`` (``ddqn_best`` also has the
        ``holdout_*`` figures); the fast trainer adds ``train_episodes``, ``train_return_curve``
        (training episodes ending in each evaluation interval), ``compiled`` and ``n_envs``.
    """
    if cfg.ddqn is None:
        raise ValueError("train_ddqn needs cfg.ddqn; add a 'ddqn:' section to the config")
    d = cfg.ddqn
    d3rlpy.seed(cfg.seed)
    algo = DoubleDQNConfig(
        learning_rate=d.learning_rate,
        batch_size=d.batch_size,
        gamma=d.gamma,
        target_update_interval=d.target_update_interval,
        encoder_factory=VectorEncoderFactory(hidden_units=list(d.hidden_units)),
    ).create(device=False)
    explorer = LinearDecayEpsilonGreedy(
        start_epsilon=d.explore_start, end_epsilon=d.explore_end, duration=d.explore_decay_steps
    )
    checkpoints = _Checkpoints(cfg, Path(out_dir))
    t_start = time.perf_counter()
    if d.trainer == "fast":
        extra = _fit_fast(algo, explorer, cfg, checkpoints, show_progress)
    else:
        extra = _fit_stock(algo, explorer, cfg, checkpoints, show_progress)
    fit_seconds = time.perf_counter() - t_start - checkpoints.eval_seconds
    missing = sorted(set(POLICY_FILES) - set(checkpoints.saved))
    if missing:  # the config validators make this unreachable
        raise RuntimeError(f"DDQN training saved no checkpoint for {missing}")
    best = checkpoints.saved["ddqn_best"]
    mean, sd = evaluate_greedy(load_policy(Path(out_dir) / best["path"], best["sha256"]), cfg, d.eval_episodes,
                               namespace=_HOLDOUT_NAMESPACE)
    best.update(holdout_return_mean=mean, holdout_return_sd=sd, holdout_episodes=d.eval_episodes)
    LOG.info("DDQN best checkpoint (step %d): eval %.1f, on %d fresh episodes %.1f (sd %.1f)",
             best["step"], best["return_mean"], d.eval_episodes, mean, sd)
    return {
        "trainer": d.trainer,
        "eval_curve": checkpoints.curve,
        "checkpoints": checkpoints.saved,
        **extra,
        "fit_seconds": fit_seconds,
        "eval_seconds": checkpoints.eval_seconds,
        "fit_steps_per_s": d.n_steps / fit_seconds if fit_seconds > 0 else None,
    }


class _Checkpoints:
    """The evaluation schedule and the saved behaviour checkpoints; called after every environment step."""

    def __init__(self, cfg: CollectConfig, out_dir: Path):
        assert cfg.ddqn is not None
        self.cfg, self.d, self.out_dir = cfg, cfg.ddqn, out_dir
        (out_dir / "policies").mkdir(parents=True, exist_ok=True)
        self.curve: list[dict[str, float | int]] = []
        self.saved: dict[str, dict[str, Any]] = {}
        self.eval_seconds = 0.0

    def _save(self, algo: Any, name: str, step: int, mean: float, sd: float) -> None:
        algo.save(str(self.out_dir / POLICY_FILES[name]))
        self.saved[name] = {"path": POLICY_FILES[name], "step": step, "return_mean": mean, "return_sd": sd,
                            "sha256": file_sha256(self.out_dir / POLICY_FILES[name])}

    def __call__(self, algo: Any, total_step: int) -> None:
        d = self.d
        is_eval = total_step % d.eval_interval_steps == 0
        is_avg = total_step == d.avg_checkpoint_step
        if not (is_eval or is_avg):
            return
        t0 = time.perf_counter()
        mean, sd = evaluate_greedy(algo, self.cfg, d.eval_episodes)
        if is_eval:
            self.curve.append({"step": total_step, "return_mean": mean, "return_sd": sd})
            LOG.info("DDQN step %d/%d: greedy eval return %.1f (sd %.1f)", total_step, d.n_steps, mean, sd)
            best = self.saved.get("ddqn_best")
            if best is None or mean > best["return_mean"]:
                self._save(algo, "ddqn_best", total_step, mean, sd)
        if is_avg:
            self._save(algo, "ddqn_avg", total_step, mean, sd)
        self.eval_seconds += time.perf_counter() - t0


def _train_seeds(cfg: CollectConfig, n: int) -> list[int]:
    """Reset seeds of the training envs (the first is the stock trainer's single env's)."""
    root = np.random.SeedSequence(cfg.seed, spawn_key=(_TRAIN_NAMESPACE,))
    first = int(root.generate_state(1)[0])
    return [first] + [int(s.generate_state(1)[0]) for s in root.spawn(n - 1)] if n > 1 else [first]


def _fit_stock(algo: Any, explorer: Any, cfg: CollectConfig, checkpoints: _Checkpoints,
               show_progress: bool) -> dict[str, Any]:
    d = cfg.ddqn
    assert d is not None
    train_seed = _train_seeds(cfg, 1)[0]
    env = make_env(seed=train_seed, max_episode_steps=cfg.max_episode_steps)
    env.reset(seed=train_seed)  # later env.reset() calls inside fit_online continue this stream
    buffer = ReplayBuffer(FIFOBuffer(d.buffer_size), env=env)
    try:
        algo.fit_online(
            env,
            buffer=buffer,
            explorer=explorer,
            n_steps=d.n_steps,
            n_steps_per_epoch=d.n_steps_per_epoch,
            update_start_step=d.update_start_step,
            logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
            show_progress=show_progress,
            callback=lambda algo_, _epoch, total_step: checkpoints(algo_, total_step),
        )
    finally:
        env.close()
    return {}


def _fit_fast(algo: Any, explorer: Any, cfg: CollectConfig, checkpoints: _Checkpoints,
              show_progress: bool) -> dict[str, Any]:
    d = cfg.ddqn
    assert d is not None
    envs = gymnasium.vector.SyncVectorEnv(
        [lambda: make_env(max_episode_steps=cfg.max_episode_steps) for _ in range(d.n_envs)]
    )
    try:
        record = fit_online_fast(
            algo, envs, explorer, n_steps=d.n_steps, buffer_size=d.buffer_size,
            update_start_step=d.update_start_step, reset_seeds=_train_seeds(cfg, d.n_envs),
            compile=d.compiled, target_tau=d.target_tau, callback=checkpoints, show_progress=show_progress,
        )
    finally:
        envs.close()
    curve = []
    ends = np.array([e.end_step for e in record.episodes])
    returns = np.array([e.episode_return for e in record.episodes])
    for lo in range(0, d.n_steps, d.eval_interval_steps):
        inside = (ends > lo) & (ends <= lo + d.eval_interval_steps)
        curve.append({"step": min(lo + d.eval_interval_steps, d.n_steps), "episodes": int(inside.sum()),
                      "return_mean": float(returns[inside].mean()) if inside.any() else None})
    return {"train_episodes": len(record.episodes), "train_return_curve": curve, "compiled": d.compiled,
            "n_envs": d.n_envs}
