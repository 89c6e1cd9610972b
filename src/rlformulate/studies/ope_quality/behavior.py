"""The behaviour policy's probabilities mu(a_t | s_t) of an OPE-quality study, computed once and kept on disk."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np

from rlformulate.data import LoggedDataset
from rlformulate.ope.behavior import behavior_probs
from rlformulate.spaces import offline_observations
from rlformulate.studies.ope_quality.config import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.plan import _behavior_source, _digest, plan_quality_study
from rlformulate.version import __version__

LOG = logging.getLogger("rlformulate")


def _write_atomic(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def prepare_behavior(cfg: OPEQualityStudyConfig, dataset: LoggedDataset, study_dir: Path) -> dict:
    """mu(a_t | s_t) of every logged row: the logged propensity, or a fitted model's.

    Saved as ``<study_dir>/behavior/mu-<key>.npy`` (N,) and reused by key. Returns a handle:
    ``{"source", "path", "key", "log_loss", "mean_neg_log_prob", "model", ...}``. ``log_loss`` is
    the model's held-out log-loss (None for logged propensities); ``mean_neg_log_prob`` is
    -mean log mu of the logged actions, the same quantity over every row, for comparison.
    """
    plan = plan_quality_study(cfg, dataset)
    source = _behavior_source(cfg, dataset.schema)
    b = cfg.ope.behavior
    key = _digest({"dataset": dataset.fingerprint, "source": source, "version": __version__,
                   **({"model": b.model_dump(), "state": plan.space.columns, "seed": cfg.seed} if source == "model" else {})})
    path = Path(study_dir) / "behavior" / f"mu-{key}.npy"
    meta = path.with_suffix(".json")
    if path.is_file() and meta.is_file():
        return json.loads(meta.read_text())
    s, frame = dataset.schema, dataset.frame
    obs = offline_observations(plan.space, frame, cfg.seed)
    fit = {} if source == "logged" else {"kind": b.model, "held_out_fraction": b.held_out_fraction,
                                         "calibrate": b.calibrate, "min_prob": b.min_prob}
    probs = behavior_probs(obs, frame[s.action].to_numpy(), s.action_size, frame[s.episode].to_numpy(),
                           frame[s.propensity].to_numpy() if source == "logged" else None, cfg.seed, **fit)
    info = {"source": probs.source, "path": str(path.resolve()), "key": key,
            "column": s.propensity if source == "logged" else None,
            "model": b.model if source == "model" else None, "log_loss": probs.log_loss,
            "mean_neg_log_prob": float(-np.mean(np.log(probs.probs))),
            "held_out_episodes": len(probs.model.held_out_episodes) if probs.model else None}
    if probs.model:
        LOG.info("behaviour model (%s, %s features): held-out log-loss %.4f nats/step over %d episodes", b.model,
                 plan.space.dim, probs.log_loss, info["held_out_episodes"])
    def save(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file object: np.save would append ".npy" to a name
            np.save(fh, probs.probs)

    _write_atomic(path, save)
    _write_atomic(meta, lambda tmp: tmp.write_text(json.dumps(info, indent=2)))
    return info
