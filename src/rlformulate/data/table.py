"""The logged table: loading, validation, fingerprint, and conversion to d3rlpy.

Every source (a built-in collector or the user's own file) produces the same table: one row
per step with episode id, step, named feature columns, the action, reward *components*,
terminal and truncated flags, and optionally the behaviour policy's probability of the
logged action. Nothing downstream knows which source the table came from.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from pandas.api.types import is_numeric_dtype

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import TableSchemaConfig


class DatasetError(ConfigError):
    """A dataset that cannot be used as logged data. Exit code 2 at the CLI."""


@dataclass(frozen=True)
class LoggedDataset:
    frame: pd.DataFrame
    schema: TableSchemaConfig
    path: Path
    fingerprint: str  # "sha256:<hex>"

    @property
    def n_transitions(self) -> int:
        return len(self.frame)

    @property
    def n_episodes(self) -> int:
        return int(self.frame[self.schema.episode].nunique())

    @property
    def feature_names(self) -> list[str]:
        return [c for cols in self.schema.features.values() for c in cols]

    def component_column(self, component: str) -> str:
        return self.schema.component_prefix + component

    def initial_rows(self) -> np.ndarray:
        """Row indices of each episode's first step, shape (n_episodes,)."""
        return np.flatnonzero(self.frame[self.schema.step].to_numpy() == 0)

    @property
    def name(self) -> str:
        """A collected table is named by its directory (``lunarlander-<key>``), a user's file by its stem."""
        return self.path.parent.name if self.path.name == "dataset.parquet" else self.path.stem

    @property
    def action_labels(self) -> dict[str, int] | None:
        """The label -> action index mapping of a file with labelled actions, else None."""
        labels = self.schema.action_labels
        return None if labels is None else {label: i for i, label in enumerate(labels)}

    def label_params(self) -> dict[str, str]:
        """The label map as a parent-run param (``dataset.action_labels``, JSON); nothing for integer actions."""
        return {} if self.action_labels is None else {"dataset.action_labels": json.dumps(self.action_labels)}

    def summary(self) -> dict:
        out = {
            "path": str(self.path),
            "fingerprint": self.fingerprint,
            "n_transitions": self.n_transitions,
            "n_episodes": self.n_episodes,
        }
        if self.action_labels is not None:
            out["action_labels"] = self.action_labels
        return out


def fingerprint_frame(frame: pd.DataFrame, schema: TableSchemaConfig) -> str:
    """Content hash of the table's values, column names and schema (not of file bytes)."""
    h = hashlib.sha256()
    h.update(json.dumps(list(map(str, frame.columns))).encode())
    h.update(schema.model_dump_json().encode())
    h.update(pd.util.hash_pandas_object(frame, index=False).to_numpy().tobytes())
    return "sha256:" + h.hexdigest()


def read_schema(path: Path) -> TableSchemaConfig:
    sidecar = path.with_name("schema.json")
    if not sidecar.is_file():
        raise DatasetError(
            f"{path}: no column schema given. Add dataset.schema to the config "
            f"or put a schema.json next to the file."
        )
    return TableSchemaConfig.model_validate_json(sidecar.read_text())


def load_dataset(path: str | Path, schema: TableSchemaConfig | None = None) -> LoggedDataset:
    """Read a Parquet or CSV logged table in the canonical layout and validate it against its schema.

    A user's own file, in whatever layout its column roles describe, is read by ``user_files.read_user_file``.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset.path: {path} does not exist")
    schema = schema or read_schema(path)
    try:
        frame = pd.read_csv(path) if path.suffix.lower() == ".csv" else pd.read_parquet(path)
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file for the user
        raise DatasetError(f"{path}: cannot be read as {path.suffix or 'parquet'}: {exc}") from None
    validate_frame(frame, schema, str(path))
    return LoggedDataset(frame, schema, path, fingerprint_frame(frame, schema))


def _first_bad_row(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _numbers(values: pd.Series) -> np.ndarray:  # (N,) float, NaN where a value is not a number
    """Numbers as floats; anything else (text, even "1.5", None, booleans: True is no step) becomes NaN.

    A canonical table is written by our collectors or read from Parquet/CSV with its types: a
    text or boolean value in a numeric column is a damaged table, not something to coerce.
    """
    if values.dtype == bool:
        return np.full(len(values), np.nan)
    if values.dtype == object or isinstance(values.dtype, pd.CategoricalDtype) or not is_numeric_dtype(values):
        values = values.astype(object).map(_as_float)
    return pd.to_numeric(values, errors="coerce").to_numpy(dtype=float)


def _as_float(v) -> float:
    """A number as a float; NaN for anything else, and for an int too large for a float (10**400: found by fuzzing,
    where ``pd.to_numeric`` raised OverflowError)."""
    if not isinstance(v, int | float | np.integer | np.floating) or isinstance(v, bool | np.bool_):
        return np.nan
    try:
        return float(v)
    except OverflowError:
        return np.nan


def _flag_values(frame: pd.DataFrame, column: str, where: str) -> np.ndarray:  # (N,) bool
    """A terminal/truncated column as booleans: bool values, or the numbers 0 and 1; anything else is refused.

    ``astype(bool)`` would make the text "False", NaN and 0.5 all true: an episode end nobody logged.
    """
    values = frame[column]
    if values.dtype == bool:
        return values.to_numpy()
    is_flag = values.map(lambda v: isinstance(v, bool | np.bool_)
                         or (isinstance(v, int | float | np.integer | np.floating) and v in (0, 1))).to_numpy(dtype=bool)
    if not is_flag.all():
        row = _first_bad_row(~is_flag)
        raise DatasetError(f"{where}: column {column!r}, row {row}: {values.iloc[row]!r} is not true/false (or 1/0)")
    return values.astype(bool).to_numpy()


def validate_frame(frame: pd.DataFrame, schema: TableSchemaConfig, where: str) -> None:
    """Check columns, types and episode structure; name the column and row of the first problem."""
    s = schema
    if s.action_size is None:
        raise DatasetError(f"{where}: the schema gives no action_size")
    required = [s.episode, s.step, s.action, s.terminal, s.truncated]
    required += [c for cols in s.features.values() for c in cols]
    required += [s.component_prefix + c for c in s.reward_components]
    if s.propensity:
        required.append(s.propensity)
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise DatasetError(f"{where}: missing column(s) {missing}; the schema expects them")
    if len(frame) == 0:
        raise DatasetError(f"{where}: the table has no rows")
    numeric = [c for cols in s.features.values() for c in cols] + [s.component_prefix + c for c in s.reward_components]
    for col in numeric:
        values = _numbers(frame[col])
        bad = ~np.isfinite(values)
        if bad.any():
            raise DatasetError(f"{where}: column {col!r}, row {_first_bad_row(bad)}: value is not a finite number")
    actions = _numbers(frame[s.action])
    bad = ~np.isfinite(actions) | (actions != np.round(actions)) | (actions < 0) | (actions >= s.action_size)
    if bad.any():
        row = _first_bad_row(bad)
        raise DatasetError(
            f"{where}: column {s.action!r}, row {row}: action {frame[s.action].iloc[row]!r} "
            f"is not an integer in [0, {s.action_size - 1}]"
        )
    term = _flag_values(frame, s.terminal, where)
    trunc = _flag_values(frame, s.truncated, where)
    both = term & trunc
    if both.any():
        raise DatasetError(f"{where}: row {_first_bad_row(both)}: terminal and truncated are both true")
    missing_id = frame[s.episode].isna().to_numpy()
    if missing_id.any():
        raise DatasetError(f"{where}: column {s.episode!r}, row {_first_bad_row(missing_id)}: no episode id")
    episode = frame[s.episode].to_numpy()
    step = _numbers(frame[s.step])
    new_episode = np.r_[True, episode[1:] != episode[:-1]]
    run_start = np.flatnonzero(new_episode)
    lengths = np.diff(np.r_[run_start, len(frame)])
    expected = np.arange(len(frame)) - np.repeat(run_start, lengths)
    bad = step != expected
    if bad.any():
        row = _first_bad_row(bad)
        raise DatasetError(
            f"{where}: column {s.step!r}, row {row}: expected step {expected[row]} of episode "
            f"{episode[row]!r}; rows must be sorted by episode and step, starting at 0"
        )
    again = pd.Series(episode[run_start]).duplicated().to_numpy()  # by hash: ids of mixed types do not sort
    if again.any():
        raise DatasetError(f"{where}: column {s.episode!r}, row {int(run_start[again][0])}: episode id "
                           f"{episode[run_start[again][0]]!r} appears in two separate runs of rows")
    last = np.r_[new_episode[1:], True]
    ended = term | trunc
    bad = last & ~ended
    if bad.any():
        raise DatasetError(
            f"{where}: row {_first_bad_row(bad)}: the episode's last step is neither terminal nor "
            f"truncated; mark it truncated if the log was cut"
        )
    bad = ended & ~last
    if bad.any():
        raise DatasetError(f"{where}: row {_first_bad_row(bad)}: episode ends (terminal/truncated) before its last row")
    if s.propensity:
        p = _numbers(frame[s.propensity])
        bad = ~(p > 0) | ~(p <= 1)
        if bad.any():
            raise DatasetError(f"{where}: column {s.propensity!r}, row {_first_bad_row(bad)}: probability must be in (0, 1]")


def to_mdp_dataset(
    observations: np.ndarray,  # (N, D) float32
    dataset: LoggedDataset,
    rewards: np.ndarray,  # (N,) float32
):
    """Build a d3rlpy MDPDataset with explicit action_size and timeouts from ``truncated``.

    d3rlpy semantics (FACTS.md): an episode ending in a timeout loses its last transition,
    because its next observation is unknown; terminal episodes keep all of theirs.
    """
    from d3rlpy.dataset import MDPDataset

    s = dataset.schema
    return MDPDataset(
        observations=np.asarray(observations, dtype=np.float32),
        actions=dataset.frame[s.action].to_numpy(dtype=np.int64).reshape(-1, 1),
        rewards=np.asarray(rewards, dtype=np.float32).reshape(-1, 1),
        terminals=dataset.frame[s.terminal].to_numpy(dtype=bool).astype(np.float32),
        timeouts=dataset.frame[s.truncated].to_numpy(dtype=bool).astype(np.float32),
        action_size=s.action_size,
    )
