"""The OPE-quality study's plan: its state space and reward against the data, and the behaviour source.

Also what identifies a policy's result (its key), the parent run's params, and the check
``rlformulate validate`` runs before any training.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from rlformulate import tracking
from rlformulate.config.load import ConfigError
from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.schemas import dataset_schema
from rlformulate.data.table import LoggedDataset
from rlformulate.fingerprint import cache_version
from rlformulate.formulation.rewards import RewardFunction, build_reward
from rlformulate.formulation.spaces import StateSpace, study_space
from rlformulate.ope.clusters import check_cluster, row_clusters
from rlformulate.policies.references import check_reference
from rlformulate.runs.execution import FlowRun, StudySession, open_session
from rlformulate.studies.ope_quality.config import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.truth import read_given_truth


@dataclass(frozen=True)
class QualityPlan:
    space: StateSpace
    reward: RewardFunction


def _plan(cfg: OPEQualityStudyConfig, schema: TableSchemaConfig) -> QualityPlan:
    space = study_space(cfg.state, schema.features)
    for key in ("standardize", "time_feature"):  # the per-step estimators (DR, WDR) read FQE's Q on raw states
        if getattr(cfg.ope.fqe, key):
            raise ConfigError(f"ope.fqe.{key}: not supported by ope_quality studies (their DR and WDR read FQE's Q on "
                              "the logged states); use it in state_space and reward studies")
    return QualityPlan(space, build_reward(cfg.reward, schema.reward_components))


def plan_quality_study(cfg: OPEQualityStudyConfig, dataset: LoggedDataset) -> QualityPlan:
    """Resolve the state space and the reward against the dataset. Raises ConfigError."""
    row_clusters(dataset, cfg.ope.bootstrap.cluster)
    return _plan(cfg, dataset.schema)


def _behavior_source(cfg: OPEQualityStudyConfig, schema: TableSchemaConfig) -> str:
    src, logged = cfg.ope.behavior.source, schema.propensity is not None
    if src == "logged" and not logged:
        raise ConfigError("ope.behavior.source: 'logged', but the table has no propensity column "
                          "(schema.propensity is null); use 'model' or 'auto'")
    return "logged" if src == "logged" or (src == "auto" and logged) else "model"


def validate_ope_quality(cfg: OPEQualityStudyConfig) -> str:
    """Check the config against its dataset (or collector) and the references that can be checked now."""
    schema, where = dataset_schema(cfg.dataset)
    plan = _plan(cfg, schema)
    check_cluster(cfg.dataset, cfg.ope.bootstrap.cluster)
    source = _behavior_source(cfg, schema)
    for i, p in enumerate(cfg.policies):
        if p.reference:
            check_reference(f"policies[{i}].reference", p.reference, cfg.dataset, schema, plan.space)
    given = read_given_truth(cfg)
    truth = "" if given is None else f"; true values given for {list(given)}"
    return (f"dataset {where}; state {plan.space.name} {plan.space.columns}; {len(cfg.policies)} policies "
            f"{[p.name for p in cfg.policies]}; estimators {cfg.ope.estimators}; behaviour probabilities {source}"
            f"{truth}")


def _digest(payload: dict, n: int = 24) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:n]


def policy_key(cfg: OPEQualityStudyConfig, name: str, fingerprint: str, behavior: dict, tracking_uri: str = "") -> str:
    """Stable id of everything a policy's result depends on (its persisted result is reused by it)."""
    spec = cfg.policy(name)
    payload = {
        "study": cfg.name, "dataset": fingerprint, "policy": spec.model_dump(mode="json"),
        "train": cfg.train_for(name).model_dump() if spec.train else None, "state": cfg.state.model_dump(),
        "reward": cfg.reward.model_dump(), "ope": cfg.ope.model_dump(), "gamma": cfg.gamma, "seed": cfg.seed,
        "ground_truth": cfg.ground_truth.model_dump(), "behavior": behavior["key"], "version": cache_version(),
        "tracking_uri": tracking_uri,
    }
    return _digest(payload)


def describe_quality_study(cfg: OPEQualityStudyConfig, dataset: LoggedDataset, tracking_uri: str, behavior: dict):
    """(policy keys, parent-run params) for ``session.open_session``."""
    plan = plan_quality_study(cfg, dataset)
    keys = {p.name: policy_key(cfg, p.name, dataset.fingerprint, behavior, tracking_uri) for p in cfg.policies}
    params = {"state": ",".join(plan.space.columns), "candidates": ",".join(keys),
              "estimators": ",".join(cfg.ope.estimators), "ope.epsilon": cfg.ope.epsilon, "ope.clip": cfg.ope.clip,
              "behavior.source": behavior["source"], **dataset.label_params()}
    return keys, params


def open_quality_session(cfg: OPEQualityStudyConfig, dataset: LoggedDataset, behavior: dict, tracking_uri: str,
                         artifact_root: str | None, study_dir: Path, flow_run: FlowRun = FlowRun(),
                         parent_run_id: str | None = None) -> StudySession:
    """``session.open_session`` for an OPE-quality study; the behaviour model's log-loss goes to the parent."""
    info = open_session(cfg, dataset, tracking_uri, artifact_root, Path(study_dir), flow_run, parent_run_id,
                        describe=partial(describe_quality_study, behavior=behavior))
    metrics = {f"behavior.{k}": behavior[k] for k in ("log_loss", "calibration_ece", "mean_neg_log_prob") if behavior.get(k) is not None}
    tracking.log_metrics(tracking_uri, info.parent_run_id, metrics)
    return info
