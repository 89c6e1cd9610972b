"""The schema a study's dataset will have, known before training: a collector's in advance, a file's from the file."""

from __future__ import annotations

from pathlib import Path

from rlformulate.config.sections import DatasetConfig, TableSchemaConfig
from rlformulate.data.sources import open_dataset
from rlformulate.data.table import read_schema


def collector_schema(source: str) -> TableSchemaConfig:
    """The table schema a built-in collector writes, known without collecting."""
    if source == "lunarlander":
        from rlformulate.envs.lunarlander import FEATURES, REWARD_COMPONENTS

        return TableSchemaConfig(features={"state": list(FEATURES)}, reward_components=list(REWARD_COMPONENTS), action_size=4)
    if source == "matb":
        from rlformulate.collect.matb import matb_schema_json

        return TableSchemaConfig.model_validate(matb_schema_json())
    raise ValueError(f"unknown collector {source!r}")


def dataset_schema(dataset: DatasetConfig) -> tuple[TableSchemaConfig, str]:
    """The schema a study's dataset will have, and where it comes from in words, without collecting.

    A ``file`` dataset is opened (and validated: DatasetError names the column or row); a built-in
    collector's schema is known in advance.
    """
    if dataset.source in ("file", "minari"):
        table = open_dataset(dataset, dataset.path)
        return table.schema, f"{table.n_transitions} rows, {table.n_episodes} episodes"
    return collector_schema(dataset.source), f"collected by '{dataset.source}'"


def dataset_groups(dataset: DatasetConfig) -> list[str]:
    """The feature groups of a study's dataset, in order, without reading the table itself."""
    if dataset.table_schema is not None:
        return list(dataset.table_schema.features)
    if dataset.source == "file":
        return list(read_schema(Path(dataset.path)).features)
    if dataset.source == "minari":
        return ["obs"]
    return list(collector_schema(dataset.source).features)
