"""The policies' true values when the config gives them (``truth``): your own system has no simulator.

The values come inline (``truth.values``) or from a file with one row per policy (``truth.file``,
its ``policy_column`` and ``value_column``). They are read and checked before any training, and again
at fan-in, where each finished policy's entry gets ``given_truth: {discounted_mean, source}``; the
estimators are then graded against it exactly as against rollouts (``graded_entries``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from rlformulate.config.load import ConfigError
from rlformulate.studies.ope_quality.config import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.report import TRUTH


def _read_table(file: str) -> pd.DataFrame:
    path = Path(file)
    if not path.is_file():
        raise ConfigError(f"truth.file: {file} does not exist")
    try:
        frame = pd.read_parquet(path) if path.suffix.lower() == ".parquet" else pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001 - any reader error is the user's file, said in one line
        raise ConfigError(f"truth.file: {file} cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0]})") \
            from None
    if frame.empty:
        raise ConfigError(f"truth.file: {file} has no rows; it needs one row per policy")
    return frame


def _from_file(cfg: OPEQualityStudyConfig) -> dict[str, float]:
    t = cfg.truth
    frame = _read_table(t.file)
    missing = [f"{c!r} (truth.{k})" for k, c in (("policy_column", t.policy_column), ("value_column", t.value_column))
               if c not in frame.columns]
    if missing:
        raise ConfigError(f"truth.file: {t.file} has no column {', '.join(missing)}; its columns are "
                          f"{list(map(str, frame.columns))}")
    names = frame[t.policy_column].astype(str)
    twice = names[names.duplicated()]
    if len(twice):
        raise ConfigError(f"truth.file: {t.file}: policy {twice.iloc[0]!r} has more than one row "
                          f"(rows {names.index[names == twice.iloc[0]].tolist()}); give one value per policy")
    values = pd.to_numeric(frame[t.value_column], errors="coerce").to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(values))
    if len(bad):
        cell = frame[t.value_column].iloc[bad[0]]
        raise ConfigError(f"truth.file: {t.file}: column {t.value_column!r}: {len(bad)} value(s) are not finite "
                          f"numbers (empty, text, NaN or inf), first for policy {names.iloc[bad[0]]!r} (row "
                          f"{int(bad[0])}): {(cell.item() if hasattr(cell, 'item') else cell)!r}")
    return dict(zip(names, values.tolist()))


def read_given_truth(cfg: OPEQualityStudyConfig) -> dict[str, float] | None:
    """Policy name -> its given true value, in the study's policy order; None without ``truth``. Raises ConfigError."""
    t = cfg.truth
    if t is None:
        return None
    where = "truth.values" if t.values is not None else "truth.file"
    values = dict(t.values) if t.values is not None else _from_file(cfg)
    names = [p.name for p in cfg.policies]
    unknown = sorted(set(values) - set(names))
    if unknown:
        column = f" (column {t.policy_column!r} of {t.file})" if t.file else ""
        raise ConfigError(f"{where}: {unknown}{column} are not policies of the study; its policies are {names}")
    given = {n: float(values[n]) for n in names if n in values}
    if len(given) < 2:
        raise ConfigError(f"{where}: only {list(given)} of the policies {names} have a true value; grading the "
                          "estimators needs at least two")
    return given


def truth_source(cfg: OPEQualityStudyConfig) -> str:
    t = cfg.truth
    return "truth.values" if t.values is not None else f"{t.file}:{t.value_column}"


def attach_given_truth(cfg: OPEQualityStudyConfig, entries: list[dict]) -> list[dict]:
    """Each policy's entry with its ``given_truth`` (``{discounted_mean, source}``) when it has one."""
    given = read_given_truth(cfg)
    if given is None:
        return entries
    source = truth_source(cfg)
    return [{**e, "given_truth": {TRUTH: given[e["name"]], "source": source}} if e["name"] in given else e
            for e in entries]


def graded_entries(entries: list[dict]) -> list[dict]:
    """The entries as the grading sees them: a given truth stands where rollouts' ``ground_truth`` would."""
    return [{**e, "ground_truth": e["given_truth"]} if e.get("given_truth") else e for e in entries]
