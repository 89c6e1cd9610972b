"""Checks every study kind runs before training: the dataset's schema (known without collecting) and policy references."""

from __future__ import annotations

from pathlib import Path

from rlformulate.collect.ddqn import POLICY_FILES
from rlformulate.config.load import ConfigError
from rlformulate.config.sections import DatasetConfig, TableSchemaConfig
from rlformulate.data import read_schema
from rlformulate.references import handle_from_policy_dir, parse_reference, policy_index, study_candidate_dir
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


def check_reference(field: str, text: str, dataset: DatasetConfig, schema: TableSchemaConfig, space) -> None:
    """Reject a policy reference that can already be seen to fail: raises ConfigError naming ``field``.

    A collector checkpoint must be one the collector saves; a study candidate must exist and see
    only features of ``space``. Other references (``models:/``, ``random``, ``train:``) are
    resolved when the study runs.
    """
    ref = parse_reference(text)
    if ref.kind == "checkpoint" and dataset.source == "lunarlander":
        saved = sorted(POLICY_FILES) if dataset.collect.needs_ddqn else []
        if ref.target not in saved:
            raise ConfigError(f"{field}: policy reference {ref.text!r}: the collector saves checkpoints {saved}"
                              + ("" if saved else " (add a ddqn_* behaviour to dataset.collect.behavior)"))
    elif ref.kind == "study":
        try:
            policy_index(handle_from_policy_dir(ref.text, "study", study_candidate_dir(ref), schema.action_size), space)
        except ConfigError as exc:
            raise ConfigError(f"{field}: {exc}") from None
