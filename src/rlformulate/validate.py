"""Check a study config against its dataset (or the collector's known schema) before training."""

from __future__ import annotations

from rlformulate.config.study import StudyConfig, TableSchemaConfig
from rlformulate.data import LoggedDataset
from rlformulate.spaces import build_space, union_space
from rlformulate.rewards import build_reward
from rlformulate.sources import open_dataset


def collector_schema(source: str) -> TableSchemaConfig:
    """The table schema a built-in collector writes, known without collecting."""
    if source == "lunarlander":
        from rlformulate.envs.lunarlander import FEATURES, REWARD_COMPONENTS

        return TableSchemaConfig(features={"state": list(FEATURES)}, reward_components=list(REWARD_COMPONENTS), action_size=4)
    if source == "matb":
        from rlformulate.collect.matb import matb_schema_json

        return TableSchemaConfig.model_validate(matb_schema_json())
    raise ValueError(f"unknown collector {source!r}")


def validate_study(cfg: StudyConfig) -> str:
    """Raise ConfigError / DatasetError naming the problem; return a one-line summary."""
    if cfg.dataset.source == "file":
        dataset: LoggedDataset = open_dataset(cfg.dataset, cfg.dataset.path)
        schema, where = dataset.schema, f"{dataset.n_transitions} rows, {dataset.n_episodes} episodes"
    else:
        schema, where = collector_schema(cfg.dataset.source), f"collected by '{cfg.dataset.source}'"
    order = [c for cols in schema.features.values() for c in cols]
    spaces = [build_space(c, schema.features, i) for i, c in enumerate(cfg.candidates)]
    union = union_space(spaces, order)
    build_reward(cfg.reward, schema.reward_components)
    return f"dataset {where}; {len(spaces)} candidates; union space {union.columns}"
