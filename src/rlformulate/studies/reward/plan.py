"""The reward study's plan: its state space, the candidate rewards and the policies' reward, against the data.

Also what identifies a reward candidate's result (its key), the parent run's params, and the
check ``rlformulate validate`` runs before any training.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from rlformulate import tracking
from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.schemas import dataset_schema
from rlformulate.data.table import LoggedDataset
from rlformulate.fingerprint import cache_version
from rlformulate.formulation.rewards import RewardFunction, build_reward
from rlformulate.formulation.spaces import StateSpace, study_space
from rlformulate.ope.clusters import check_cluster, row_clusters
from rlformulate.policies.references import check_reference
from rlformulate.runs.execution import FlowRun, StudySession, open_session
from rlformulate.studies.reward.config import RewardStudyConfig

ROLES = ("good", "bad")


@dataclass(frozen=True)
class RewardPlan:
    space: StateSpace
    rewards: dict[str, RewardFunction]
    policy_reward: RewardFunction


def _plan(cfg: RewardStudyConfig, schema: TableSchemaConfig) -> RewardPlan:
    space = study_space(cfg.state, schema.features)
    comps = schema.reward_components
    rewards = {r.name: build_reward(r, comps, f"rewards[{i}]") for i, r in enumerate(cfg.rewards)}
    return RewardPlan(space, rewards, build_reward(cfg.policy_reward, comps, "policy_reward"))


def plan_reward_study(cfg: RewardStudyConfig, dataset: LoggedDataset) -> RewardPlan:
    """Resolve the state space and the rewards against the dataset. Raises ConfigError."""
    row_clusters(dataset, cfg.ope.bootstrap.cluster)
    return _plan(cfg, dataset.schema)


def validate_reward_study(cfg: RewardStudyConfig) -> str:
    """Check the config against its dataset (or collector) and the references that can be checked now."""
    schema, where = dataset_schema(cfg.dataset)
    plan = _plan(cfg, schema)
    check_cluster(cfg.dataset, cfg.ope.bootstrap.cluster)
    for role in ROLES:
        check_reference(role, getattr(cfg, role), cfg.dataset, schema, plan.space)
    return (f"dataset {where}; state {plan.space.name} {plan.space.columns}; {len(plan.rewards)} reward "
            f"candidates {list(plan.rewards)}; good {cfg.good}, bad {cfg.bad}")


def _digest(payload: dict, n: int = 24) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:n]


def reward_key(cfg: RewardStudyConfig, name: str, fingerprint: str, policies: dict, tracking_uri: str = "") -> str:
    """Stable id of everything a reward candidate's result depends on (its result is reused by it)."""
    reward = next(r for r in cfg.rewards if r.name == name)
    payload = {
        "study": cfg.name, "dataset": fingerprint, "reward": reward.model_dump(), "state": cfg.state.model_dump(),
        "ope": cfg.ope.model_dump(), "separation": cfg.separation.model_dump(), "gamma": cfg.gamma, "seed": cfg.seed,
        "policies": {r: [p["handle"]["reference"], p["handle"]["fingerprint"]] for r, p in policies.items()},
        "validation": [cfg.validation.model_dump(), cfg.train.model_dump(), cfg.ground_truth.model_dump()]
        if cfg.validation.enabled else None,
        "version": cache_version(), "tracking_uri": tracking_uri,
    }
    return _digest(payload)


def describe_reward_study(cfg: RewardStudyConfig, dataset: LoggedDataset, tracking_uri: str, policies: dict):
    """(candidate keys, parent-run params) for ``session.open_session``."""
    plan = plan_reward_study(cfg, dataset)
    keys = {n: reward_key(cfg, n, dataset.fingerprint, policies, tracking_uri) for n in plan.rewards}
    params = {"state": ",".join(plan.space.columns), "candidates": ",".join(plan.rewards), "good": cfg.good,
              "bad": cfg.bad, "separation.estimator": cfg.separation.estimator, **dataset.label_params()}
    return keys, params


def open_reward_session(cfg: RewardStudyConfig, dataset: LoggedDataset, policies: dict, tracking_uri: str,
                        artifact_root: str | None, study_dir: Path, flow_run: FlowRun = FlowRun(),
                        parent_run_id: str | None = None) -> StudySession:
    """``session.open_session`` for a reward study; the parent run also gets ``policies.json``."""
    info = open_session(cfg, dataset, tracking_uri, artifact_root, Path(study_dir), flow_run, parent_run_id,
                        describe=partial(describe_reward_study, policies=policies))
    tracking.log_dict(tracking_uri, info.parent_run_id, policies, "policies.json")
    return info
