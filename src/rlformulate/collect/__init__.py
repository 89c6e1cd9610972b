"""Logging Lunar Lander data sets from behaviour policies (random, heuristic, Double DQN).

The names are loaded on first use (PEP 562): importing a submodule such as ``rlformulate.collect.matb``
(a collector's schema, read while a config loads) must not import d3rlpy and torch through ``ddqn``.
"""

from importlib import import_module

_WHERE = {
    "BehaviorSpec": "rlformulate.config.collect",
    "CollectConfig": "rlformulate.config.collect",
    "DDQNConfig": "rlformulate.config.collect",
    "collect_lunarlander": "rlformulate.collect.logger",
    "dataset_schema_json": "rlformulate.collect.logger",
    "train_ddqn": "rlformulate.collect.ddqn",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(_WHERE[name]), name)
