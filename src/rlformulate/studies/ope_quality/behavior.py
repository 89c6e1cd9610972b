"""The behaviour policy's probabilities mu(a_t | s_t) of an OPE-quality study, computed once and kept on disk."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from rlformulate.data.table import LoggedDataset
from rlformulate.files import write_atomic
from rlformulate.fingerprint import cache_version, reuse_saved
from rlformulate.formulation.spaces import offline_observations
from rlformulate.ope.behavior import behavior_probs
from rlformulate.studies.ope_quality.config import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.plan import (
    _behavior_source,
    _digest,
    plan_quality_study,
)

LOG = logging.getLogger("rlformulate")


def prepare_behavior(cfg: OPEQualityStudyConfig, dataset: LoggedDataset, study_dir: Path) -> dict:
    """mu(a_t | s_t) of every logged row: the logged propensity, or a cross-fitted model's.

    The model sees every logged feature (``ope.behavior.features: all``) or the study's state
    space, and each row is scored by a model fitted on the other ``ope.behavior.folds`` folds of
    episodes. Saved as ``<study_dir>/behavior/mu-<key>.npy`` (N,) and reused by key. Returns a
    handle: ``{"source", "path", "key", "log_loss", "calibration_ece", "mean_neg_log_prob", ...}``.
    ``log_loss`` is the model's out-of-fold log-loss over every row (None for logged
    propensities); ``mean_neg_log_prob`` is -mean log mu of the logged actions, for comparison.
    """
    plan = plan_quality_study(cfg, dataset)
    source = _behavior_source(cfg, dataset.schema)
    b = cfg.ope.behavior
    columns = list(dataset.feature_names) if b.features == "all" else plan.space.columns
    key = _digest({"dataset": dataset.fingerprint, "source": source, "version": cache_version(),
                   **({"model": b.model_dump(), "features": columns, "seed": cfg.seed} if source == "model" else {})})
    path = Path(study_dir) / "behavior" / f"mu-{key}.npy"
    meta = path.with_suffix(".json")
    if path.is_file() and meta.is_file() and reuse_saved():
        return json.loads(meta.read_text())
    s, frame = dataset.schema, dataset.frame
    obs = frame[columns].to_numpy(dtype=np.float32) if b.features == "all" else \
        offline_observations(plan.space, frame, cfg.seed)
    fit = {} if source == "logged" else {"kind": b.model, "folds": b.folds, "calibrate": b.calibrate,
                                         "min_prob": b.min_prob}
    probs = behavior_probs(obs, frame[s.action].to_numpy(), s.action_size, frame[s.episode].to_numpy(),
                           frame[s.propensity].to_numpy() if source == "logged" else None, cfg.seed, **fit)
    info = {"source": probs.source, "path": str(path.resolve()), "key": key,
            "column": s.propensity if source == "logged" else None,
            "model": b.model if source == "model" else None, "log_loss": probs.log_loss,
            "mean_neg_log_prob": float(-np.mean(np.log(probs.probs))),
            "folds": b.folds if probs.cross_fit else None,
            "features": columns if probs.cross_fit else None,
            "calibration_ece": probs.cross_fit.calibration_ece if probs.cross_fit else None}
    if probs.cross_fit:
        LOG.info("behaviour model (%s on %d features, %d folds by episode): out-of-fold log-loss %.4f nats/step, "
                 "calibration error %.3f", b.model, len(columns), b.folds, probs.log_loss, info["calibration_ece"])

    write_atomic(path, lambda fh: np.save(fh, probs.probs))  # a file object: np.save would append ".npy" to a name
    write_atomic(meta, json.dumps(info, indent=2))
    return info
