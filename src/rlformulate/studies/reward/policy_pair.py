"""The good and bad policies of a reward study (pi+ and pi-), and the value FQE gives a policy per state."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from rlformulate.data.table import LoggedDataset
from rlformulate.evaluation.ground_truth import rollout
from rlformulate.ope.fqe.fit import initial_state_values
from rlformulate.policies.references import (
    PolicyHandle,
    load_policy,
    parse_reference,
    policy_index,
    resolve_reference,
)
from rlformulate.policies.trained import train_cql_policy
from rlformulate.policies.wrappers import ProjectedPolicy
from rlformulate.studies.reward.config import RewardStudyConfig
from rlformulate.studies.reward.plan import ROLES, RewardPlan, plan_reward_study

LOG = logging.getLogger("rlformulate")


def train_policy(cfg: RewardStudyConfig, name: str, dataset: LoggedDataset, plan: RewardPlan,
                 study_dir: Path) -> PolicyHandle:
    """``train:<name>``: CQL on the study's state space with ``policy_reward``; reused when already saved."""
    spec = cfg.trained_policy(name)
    return train_cql_policy(name, dataset, plan.space, cfg.state, plan.policy_reward, cfg.train_for(spec.train),
                            spec.data_fraction, cfg.gamma, cfg.seed, study_dir, label=f"train:{name}")


def prepare_policies(cfg: RewardStudyConfig, dataset: LoggedDataset, study_dir: Path,
                     tracking_uri: str | None = None) -> dict:
    """Resolve (or train) pi+ and pi- once; roll them out when ground truth is enabled.

    References that need no training are resolved first, so a bad one is rejected (ConfigError)
    before anything trains. Returns ``{role: {"handle": PolicyHandle dict, "ground_truth": dict | None}}``.
    """
    plan = plan_reward_study(cfg, dataset)
    handles: dict[str, PolicyHandle] = {}
    refs = {role: parse_reference(getattr(cfg, role)) for role in ROLES}
    for role in sorted(ROLES, key=lambda r: refs[r].kind == "train"):
        ref = refs[role]
        if ref.kind == "train":
            handles[role] = train_policy(cfg, ref.target, dataset, plan, study_dir)
        else:
            handles[role] = resolve_reference(ref.text, dataset, tracking_uri, Path(study_dir) / "references")
            policy_index(handles[role], plan.space)
    out = {}
    for role in ROLES:
        gt = None
        if cfg.ground_truth.enabled:
            g = cfg.ground_truth
            policy = ProjectedPolicy(load_policy(handles[role], cfg.seed), policy_index(handles[role], plan.space))
            gt = rollout(policy, plan.space, g.env, g.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                         max_episode_steps=g.max_episode_steps).to_dict()
            LOG.info("%s policy %s: true return %.1f (sd %.1f) over %d episodes", role, handles[role].reference,
                     gt["return_mean"], gt["return_std"], gt["episodes"])
        out[role] = {"handle": handles[role].to_dict(), "ground_truth": gt}
    return out


def policy_values(fqe, policy, observations: np.ndarray) -> np.ndarray:
    """V(s) per state, (n,): Q(s, pi(s)), or sum_a pi(a|s) Q(s, a) for a stochastic policy (the random one)."""
    return initial_state_values(fqe, observations, policy)
