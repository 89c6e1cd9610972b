"""``dataset.source: minari``: a local Minari dataset (an id under $MINARI_DATASETS_PATH, or its directory) as a logged table.

Each Minari step becomes one row: ``episode`` (the episode id), ``step``, the observation as the
feature group ``obs`` (columns ``obs_0 .. obs_{D-1}``), ``action``, the reward as the single component
``reward``, and the terminal and truncated flags. An episode that ends with neither is marked truncated
(the log was cut), as for a user's file. An episode of one step that does not end in a terminal
(or of no step) has no transition: it is dropped with a warning, as d3rlpy drops it. Minari's final
observation (one more than there are steps) has no row of its own. Only discrete action spaces and
flat Box observations fit a discrete CQL study; anything else is rejected naming the space.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import (
    DatasetError,
    LoggedDataset,
    fingerprint_frame,
    validate_frame,
)

log = logging.getLogger(__name__)


def _open(ref: str | Path):
    try:
        import minari
    except ImportError:
        raise DatasetError("dataset.source: minari needs the minari package: pip install 'rlformulate[minari]' "
                           "(minari==0.5.4)") from None

    path = Path(ref)
    data_dir = path / "data" if (path / "data" / "metadata.json").is_file() else path
    if (data_dir / "metadata.json").is_file():
        try:
            return minari.MinariDataset(data_dir)
        except Exception as exc:  # noqa: BLE001 - a damaged dataset is the user's to fix
            raise DatasetError(f"dataset.path: {ref}: cannot be read as a Minari dataset "
                               f"({type(exc).__name__}: {exc})") from None
    try:
        return minari.load_dataset(str(ref))
    except Exception as exc:  # noqa: BLE001 - an unknown id: say where it was looked for
        local = sorted(minari.list_local_datasets())
        raise DatasetError(f"dataset.path: {str(ref)!r} is neither a Minari dataset directory nor a local dataset id "
                           f"({type(exc).__name__}: {exc}); local ids: {local or 'none'} (MINARI_DATASETS_PATH "
                           f"sets where they live)") from None


def read_minari(ref: str | Path) -> LoggedDataset:
    """The Minari dataset ``ref`` as a logged table. Raises DatasetError naming the path and the problem."""
    import gymnasium as gym

    dataset = _open(ref)
    act, obs = dataset.spec.action_space, dataset.spec.observation_space
    if not isinstance(act, gym.spaces.Discrete) or act.start != 0:
        raise DatasetError(f"dataset.path: {ref}: action space {act}; the studies need Discrete(n) actions 0..n-1")
    if not isinstance(obs, gym.spaces.Box) or len(obs.shape) != 1:
        raise DatasetError(f"dataset.path: {ref}: observation space {obs}; the studies need a flat Box (D,)")
    features = [f"obs_{i}" for i in range(obs.shape[0])]
    parts, lone = [], []
    for ep in dataset.iterate_episodes():
        n = len(ep.actions)
        if n == 0 or (n == 1 and not bool(np.asarray(ep.terminations)[-1])):  # no transition (as d3rlpy drops it)
            lone.append(int(ep.id))
            continue
        part = pd.DataFrame(np.asarray(ep.observations, dtype=np.float64)[:n], columns=features)  # (n, D)
        terminal = np.asarray(ep.terminations, dtype=bool)
        truncated = np.asarray(ep.truncations, dtype=bool) & ~terminal
        truncated[-1] |= not terminal[-1]  # ended with neither: the log was cut
        part.insert(0, "step", np.arange(n))
        part.insert(0, "episode", int(ep.id))
        part["action"] = np.asarray(ep.actions, dtype=np.int64).reshape(n)
        part["reward"] = np.asarray(ep.rewards, dtype=np.float64)
        part["terminal"], part["truncated"] = terminal, truncated
        parts.append(part)
    if not parts:
        raise DatasetError(f"dataset.path: {ref}: the Minari dataset has no episodes" + (
            f" with a transition ({len(lone)} of one step that ends in a timeout, or none)" if lone else ""))
    if lone:
        log.warning("%s: dropped %d episode(s) of one step that ends in a timeout, not a terminal, or of none (no "
                    "transition; d3rlpy drops them too): ids %s", ref, len(lone), lone[:5])
    frame = pd.concat(parts, ignore_index=True)
    schema = TableSchemaConfig(features={"obs": features}, reward_components=["reward"], component_prefix="",
                               propensity=None, behavior_policy=None, action_size=int(act.n))
    where = f"{ref} (Minari)"
    validate_frame(frame, schema, where)
    return LoggedDataset(frame, schema, Path(ref), fingerprint_frame(frame, schema))
