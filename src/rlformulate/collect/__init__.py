"""Logging Lunar Lander data sets from behaviour policies (random, heuristic, Double DQN)."""

from rlformulate.collect.ddqn import train_ddqn
from rlformulate.collect.logger import collect_lunarlander, dataset_schema_json
from rlformulate.config.collect import BehaviorSpec, CollectConfig, DDQNConfig

__all__ = [
    "BehaviorSpec",
    "CollectConfig",
    "DDQNConfig",
    "collect_lunarlander",
    "dataset_schema_json",
    "train_ddqn",
]
