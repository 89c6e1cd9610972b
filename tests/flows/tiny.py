"""A CI-sized variant of the quick Lunar Lander config: seconds, not minutes."""

from pathlib import Path

from rlformulate import load_config

QUICK = Path(__file__).resolve().parents[2] / "configs/lunarlander/state_space.quick.yaml"

TINY = [
    "name=tiny-state-space",
    "dataset.collect.ddqn.n_steps=400",
    "dataset.collect.ddqn.n_steps_per_epoch=200",
    "dataset.collect.ddqn.update_start_step=100",
    "dataset.collect.ddqn.explore_decay_steps=300",
    "dataset.collect.ddqn.eval_interval_steps=200",
    "dataset.collect.ddqn.eval_episodes=1",
    "dataset.collect.ddqn.avg_checkpoint_step=200",
    "dataset.collect.ddqn.hidden_units=[32, 32]",
    "dataset.collect.ddqn.buffer_size=1000",
    "dataset.collect.max_episode_steps=200",
    "dataset.collect.behavior=[{policy: random, episodes: 4}, {policy: ddqn_best, epsilon: 0.5, episodes: 2}, "
    "{policy: heuristic, epsilon: 0.1, episodes: 6}]",
    "train.n_steps=200", "train.n_steps_per_epoch=100", "train.hidden_units=[32, 32]", "train.batch_size=32",
    "ope.fqe.n_steps=200", "ope.fqe.n_steps_per_epoch=100", "ope.fqe.hidden_units=[32, 32]", "ope.fqe.batch_size=32",
    "ope.bootstrap.n_resamples=200",
    "ground_truth.episodes=3", "ground_truth.n_envs=3", "ground_truth.max_episode_steps=200",
    "runtime.show_progress=false",
]


def tiny_config(*extra: str):
    return load_config(QUICK, TINY + list(extra))
