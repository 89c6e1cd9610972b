"""``rlformulate export``: a logged table, as a study read it, written with its schema.

The source is a study directory (its ``result.json`` names the dataset and the config that read it)
or a stored table with a ``schema.json`` beside it (a collected dataset). The export is the table
after the checks and normalisation of ``dataset.source: file`` (steps from 0, terminal and
truncated columns, every other column kept), as ``dataset.parquet``, and its resolved column roles
as ``schema.json``. Labelled actions are written as their labels, with ``action_labels`` in the
schema, so ``dataset.source: file`` on the export (no ``dataset.schema`` needed) reads back the same
table, with the same fingerprint.

``--to minari`` writes a local Minari dataset instead (``export_minari``): it holds one reward per
step, so the components are summed (with the study's reward weights when the target is a study
whose config has a ``reward``), and every feature, in schema order, becomes the observation.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import DatasetConfig
from rlformulate.data.sources import open_dataset
from rlformulate.data.table import LoggedDataset, load_dataset
from rlformulate.files import write_atomic, write_json_atomic

FORMATS = ("parquet", "minari")


def _from_study(result_path: Path) -> LoggedDataset:
    try:
        result = json.loads(result_path.read_text())
        cfg = DatasetConfig.model_validate(result["config"]["dataset"])
        path, fingerprint = Path(result["dataset"]["path"]), result["dataset"]["fingerprint"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{result_path}: not a study's result.json ({type(exc).__name__}: {exc})") from None
    data = open_dataset(cfg, path)
    if data.fingerprint != fingerprint:
        raise ConfigError(f"{result_path}: the dataset {path} has changed since the study read it (fingerprint "
                          f"{data.fingerprint}, the study's {fingerprint}); export the file itself, or rerun the study")
    return data


def dataset_to_export(target: str | Path) -> LoggedDataset:
    """The logged table of a study directory, its result.json, or a stored table (schema.json beside it).

    Raises ConfigError (DatasetError) naming the target and what it lacks.
    """
    target = Path(target)
    result = target / "result.json" if target.is_dir() else target if target.name == "result.json" else None
    if result is not None and result.is_file():
        return _from_study(result)
    table = target / "dataset.parquet" if target.is_dir() else target
    if table.is_file():
        return load_dataset(table)
    raise ConfigError(f"{target}: neither a study directory (with result.json) nor a dataset (a .parquet or .csv "
                      f"table with schema.json beside it, or a directory holding dataset.parquet)")


def export_parquet(data: LoggedDataset, out_dir: Path) -> Path:
    """Write ``out_dir/dataset.parquet`` and ``out_dir/schema.json``, each atomically; returns the table's path."""
    frame, schema = data.frame.copy(), data.schema
    if schema.action_labels is not None:  # the file's own labels, so reading the export maps them the same way
        frame[schema.action] = np.asarray(schema.action_labels, dtype=object)[frame[schema.action].to_numpy()]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "dataset.parquet", lambda fh: frame.to_parquet(fh, index=False))
    write_json_atomic(schema.model_dump(mode="json"), out_dir / "schema.json")
    return out_dir / "dataset.parquet"


def reward_weights(target: str | Path, data: LoggedDataset) -> dict[str, float]:
    """The study's reward weights when ``target`` is a study with a ``reward``; else every component, weight 1."""
    target = Path(target)
    result = target / "result.json" if target.is_dir() else target
    if result.name == "result.json" and result.is_file():
        weights = (json.loads(result.read_text()).get("config", {}).get("reward") or {}).get("weights")
        if weights:
            return {c: float(w) for c, w in weights.items()}
    return {c: 1.0 for c in data.schema.reward_components}


def export_minari(data: LoggedDataset, dataset_id: str, weights: dict[str, float]) -> str:
    """Write ``data`` as the local Minari dataset ``dataset_id`` (under $MINARI_DATASETS_PATH); returns its id.

    Observations (n + 1, D) per episode: the table has no observation after an episode's last step,
    so its last row's is repeated there. Rewards are ``sum_c weights[c] * component_c``. Raises
    ConfigError, before writing anything, when minari is missing or the id exists.
    """
    try:
        import gymnasium as gym
        import minari
        from minari.data_collector.episode_buffer import EpisodeBuffer
    except ImportError:
        raise ConfigError("--to minari needs the minari package: pip install 'rlformulate[minari]' (minari==0.5.4)") \
            from None
    if dataset_id in minari.list_local_datasets():
        raise ConfigError(f"--output {dataset_id}: a local Minari dataset with this id exists already; give another "
                          f"id (namespace/name-vN) or delete it (minari delete {dataset_id})")
    s, f = data.schema, data.frame
    obs = f[data.feature_names].to_numpy(dtype=np.float32)  # (N, D)
    reward = sum(w * f[data.component_column(c)].to_numpy(dtype=np.float64) for c, w in weights.items())  # (N,)
    buffers = []
    for i, (_, rows) in enumerate(f.groupby(s.episode, sort=False)):
        idx = rows.index.to_numpy()
        buffers.append(EpisodeBuffer(
            id=i, observations=np.concatenate([obs[idx], obs[idx[-1:]]]), actions=rows[s.action].to_numpy(np.int64),
            rewards=reward[idx].tolist(), terminations=rows[s.terminal].astype(bool).tolist(),
            truncations=rows[s.truncated].astype(bool).tolist()))
    labels = "" if s.action_labels is None else "; actions: " + ", ".join(
        f"{i}={label}" for i, label in enumerate(s.action_labels))
    minari.create_dataset_from_buffers(
        dataset_id, buffers, algorithm_name="logged (rlformulate export)",
        action_space=gym.spaces.Discrete(s.action_size),
        observation_space=gym.spaces.Box(-np.inf, np.inf, (len(data.feature_names),), np.float32),
        description=f"{data.name} (fingerprint {data.fingerprint}): observation = {data.feature_names}; reward = "
                    + " + ".join(f"{w:g}*{c}" for c, w in weights.items()) + labels)
    return dataset_id
