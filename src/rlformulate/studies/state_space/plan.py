"""The state-space study's plan: candidate spaces, their union and the reward, resolved against the data.

Also what identifies a candidate's result (its key) and its trained policy (its training key), the
parent run's params, and the check ``rlformulate validate`` runs before any training.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from rlformulate.data.schemas import dataset_schema
from rlformulate.data.table import LoggedDataset
from rlformulate.fingerprint import cache_version
from rlformulate.formulation.rewards import RewardFunction, build_reward
from rlformulate.formulation.spaces import StateSpace, build_space, union_space
from rlformulate.ope.clusters import check_cluster, row_clusters
from rlformulate.runs.execution import FlowRun, StudySession, open_session
from rlformulate.studies.state_space.config import StudyConfig


@dataclass(frozen=True)
class StudyPlan:
    spaces: dict[str, StateSpace]
    union: StateSpace
    reward: RewardFunction


def plan_study(cfg: StudyConfig, dataset: LoggedDataset) -> StudyPlan:
    """Resolve candidates, their union and the reward against the dataset. Raises ConfigError."""
    groups = dataset.schema.features
    spaces = {c.name: build_space(c, groups, i) for i, c in enumerate(cfg.candidates)}
    union = union_space(list(spaces.values()), dataset.feature_names)
    reward = build_reward(cfg.reward, dataset.schema.reward_components)
    row_clusters(dataset, cfg.ope.bootstrap.cluster)  # a bad ope.bootstrap.cluster fails here, before any training
    return StudyPlan(spaces, union, reward)


def _key(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]


def training_key(cfg: StudyConfig, name: str, fingerprint: str, tracking_uri: str = "") -> str:
    """Stable id of what a candidate's CQL policy depends on: its result's key without the OPE and ground truth.

    Study name, dataset fingerprint, the candidate's spec, its training config, reward, gamma, seed,
    the package version and the tracking URI. A study rerun with other FQE or ground-truth settings
    reuses the trained policy under this key and only scores it again.
    """
    cand = next(c for c in cfg.candidates if c.name == name)
    return _key({
        "study": cfg.name, "dataset": fingerprint, "candidate": cand.model_dump(mode="json"),
        "train": cfg.train_for(name).model_dump(), "reward": cfg.reward.model_dump(), "gamma": cfg.gamma,
        "seed": cfg.seed, "version": cache_version(), "tracking_uri": tracking_uri,
    })


def candidate_key(cfg: StudyConfig, name: str, fingerprint: str, tracking_uri: str = "") -> str:
    """Stable id of everything a candidate's result depends on.

    Its ``training_key`` with the OPE config and the ground-truth settings. Same key, same result: a
    finished candidate with this key is reused instead of trained and scored again.
    """
    return _key({"training": training_key(cfg, name, fingerprint, tracking_uri), "ope": cfg.ope.model_dump(),
                 "ground_truth": cfg.ground_truth.model_dump()})


def validate_study(cfg: StudyConfig) -> str:
    """Raise ConfigError / DatasetError naming the problem; return a one-line summary."""
    schema, where = dataset_schema(cfg.dataset)
    order = [c for cols in schema.features.values() for c in cols]
    spaces = [build_space(c, schema.features, i) for i, c in enumerate(cfg.candidates)]
    union = union_space(spaces, order)
    build_reward(cfg.reward, schema.reward_components)
    check_cluster(cfg.dataset, cfg.ope.bootstrap.cluster)
    return f"dataset {where}; {len(spaces)} candidates; union space {union.columns}"


def describe_state_space(cfg: StudyConfig, dataset: LoggedDataset, tracking_uri: str) -> tuple[dict, dict]:
    """Candidate keys and parent-run params of a state-space study."""
    plan = plan_study(cfg, dataset)
    keys = {name: candidate_key(cfg, name, dataset.fingerprint, tracking_uri) for name in plan.spaces}
    return keys, {"union_features": ",".join(plan.union.columns), "candidates": ",".join(plan.spaces),
                  **dataset.label_params()}


def open_state_space_session(cfg: StudyConfig, dataset: LoggedDataset, tracking_uri: str, artifact_root: str | None,
                             study_dir: Path, flow_run: FlowRun = FlowRun(),
                             parent_run_id: str | None = None) -> StudySession:
    """``session.open_session`` for a state-space study."""
    return open_session(cfg, dataset, tracking_uri, artifact_root, Path(study_dir), flow_run, parent_run_id,
                        describe=describe_state_space)
