"""The reward-selection study as plain functions (no Prefect): plan, policies, one reward candidate.

The paper's method (section "Reward Function Selection via Off-Policy Evaluation"): for each
candidate reward, relabel the logged data, fit FQE for a good policy pi+ and a bad policy pi-
on the study's state space, and measure how far apart the two distributions of per-initial-state
values are (``rlformulate.separation``). The flow in ``flows/reward.py`` calls these in order.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rlformulate import __version__, tracking
from rlformulate.config.reward import RewardStudyConfig
from rlformulate.config.study import TableSchemaConfig
from rlformulate.data import LoggedDataset, to_mdp_dataset
from rlformulate.ope.bootstrap import bootstrap_mean
from rlformulate.policies import ProjectedPolicy, RandomPolicy
from rlformulate.references import PolicyHandle, load_policy, parse_reference, policy_index, resolve_reference
from rlformulate.rewards import RewardFunction, build_reward
from rlformulate.rollout import rollout
from rlformulate.separation import separation
from rlformulate.spaces import StateSpace, offline_observations, study_space
from rlformulate.study import NullRecorder, TrackingHandle, in_child_run, save_policy
from rlformulate.train import fit_cql, fit_fqe, initial_state_values
from rlformulate.trained_policy import train_cql_policy

LOG = logging.getLogger("rlformulate")
ROLES = ("good", "bad")
SEPARATION_METRICS = ("mean_good", "mean_bad", "mean_difference", "mean_difference_ci_low",
                      "mean_difference_ci_high", "js", "kl", "cohens_d")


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
    return _plan(cfg, dataset.schema)


def validate_reward_study(cfg: RewardStudyConfig) -> str:
    """Check the config against its dataset (or collector) and the references that can be checked now."""
    from rlformulate.validate import check_reference, dataset_schema

    schema, where = dataset_schema(cfg.dataset)
    plan = _plan(cfg, schema)
    for role in ROLES:
        check_reference(role, getattr(cfg, role), cfg.dataset, schema, plan.space)
    return (f"dataset {where}; state {plan.space.name} {plan.space.columns}; {len(plan.rewards)} reward "
            f"candidates {list(plan.rewards)}; good {cfg.good}, bad {cfg.bad}")


# ---- the good and bad policies ---------------------------------------------------------------


def _digest(payload: dict, n: int = 24) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:n]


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


# ---- one reward candidate --------------------------------------------------------------------


def reward_key(cfg: RewardStudyConfig, name: str, fingerprint: str, policies: dict, tracking_uri: str = "") -> str:
    """Stable id of everything a reward candidate's result depends on (its result is reused by it)."""
    reward = next(r for r in cfg.rewards if r.name == name)
    payload = {
        "study": cfg.name, "dataset": fingerprint, "reward": reward.model_dump(), "state": cfg.state.model_dump(),
        "ope": cfg.ope.model_dump(), "separation": cfg.separation.model_dump(), "gamma": cfg.gamma, "seed": cfg.seed,
        "policies": {r: [p["handle"]["reference"], p["handle"]["fingerprint"]] for r, p in policies.items()},
        "validation": [cfg.validation.model_dump(), cfg.train.model_dump(), cfg.ground_truth.model_dump()]
        if cfg.validation.enabled else None,
        "version": __version__, "tracking_uri": tracking_uri,
    }
    return _digest(payload)


def describe_reward_study(cfg: RewardStudyConfig, dataset: LoggedDataset, tracking_uri: str, policies: dict):
    """(candidate keys, parent-run params) for ``session.open_session``."""
    plan = plan_reward_study(cfg, dataset)
    keys = {n: reward_key(cfg, n, dataset.fingerprint, policies, tracking_uri) for n in plan.rewards}
    params = {"state": ",".join(plan.space.columns), "candidates": ",".join(plan.rewards), "good": cfg.good,
              "bad": cfg.bad, "separation.estimator": cfg.separation.estimator}
    return keys, params


def open_reward_session(cfg: RewardStudyConfig, dataset: LoggedDataset, policies: dict, tracking_uri: str,
                        artifact_root: str | None, study_dir: Path, flow_run: tuple[str, str] = ("", ""),
                        parent_run_id: str | None = None) -> dict:
    """``session.open_session`` for a reward study; the parent run also gets ``policies.json``."""
    from functools import partial

    from rlformulate.session import open_session

    info = open_session(cfg, dataset, tracking_uri, artifact_root, Path(study_dir), flow_run, parent_run_id,
                        describe=partial(describe_reward_study, policies=policies))
    tracking.log_dict(tracking_uri, info["parent_run_id"], policies, "policies.json")
    return info


def policy_values(fqe, policy, observations: np.ndarray) -> np.ndarray:
    """V(s) per state, (n,): Q(s, pi(s)), or the mean over actions for the uniform random policy."""
    if isinstance(getattr(policy, "algo", policy), RandomPolicy):
        obs = np.asarray(observations, dtype=np.float32)
        n_actions = getattr(policy, "algo", policy).action_size
        q = [np.asarray(fqe.predict_value(obs, np.full(len(obs), a)), dtype=np.float64) for a in range(n_actions)]
        return np.mean(q, axis=0).reshape(-1)
    return initial_state_values(fqe, observations)


def score_reward(cfg: RewardStudyConfig, name: str, dataset: LoggedDataset, policies: dict, work_dir: Path,
                 recorder=None) -> dict:
    """Relabel with reward ``name``, fit FQE for pi+ and pi-, measure their separation (+ validation).

    Returns the candidate's ``result.json`` entry (without MLflow ids). Pure library work.
    """
    from rlformulate.reward_results import plot_separation

    rec = recorder or NullRecorder()
    started = time.perf_counter()
    plan = plan_reward_study(cfg, dataset)
    reward, space = plan.rewards[name], plan.space
    bars = cfg.runtime.show_progress and cfg.runtime.workers() == 1
    rec.params({"candidate": name, "reward.weights": json.dumps(reward.weights), "state": ",".join(space.columns),
                "good": cfg.good, "bad": cfg.bad, "seed": cfg.seed, "gamma": cfg.gamma,
                "dataset.fingerprint": dataset.fingerprint, "rlformulate.version": __version__,
                **{f"separation.{k}": v for k, v in cfg.separation.model_dump().items()},
                **{f"ope.fqe.{k}": v for k, v in cfg.ope.fqe.model_dump().items()}})
    rewards = reward.relabel(dataset)
    obs = offline_observations(space, dataset.frame, cfg.seed)
    init_obs = obs[dataset.initial_rows()]
    mdp = to_mdp_dataset(obs, dataset, rewards)
    boot = cfg.ope.bootstrap
    values, ope = {}, {}
    for role in ROLES:
        handle = PolicyHandle.from_dict(policies[role]["handle"])
        policy = ProjectedPolicy(load_policy(handle, cfg.seed), policy_index(handle, space))
        fqe, curve = fit_fqe(policy, mdp, cfg.ope.fqe, cfg.gamma, cfg.seed, init_obs,
                             logger_adapter=rec.adapter(f"fqe_{role}"), show_progress=bars, label=f"{name} FQE {role}")
        for epoch, v in enumerate(curve, start=1):
            rec.metrics({f"fqe_{role}.initial_value": v}, step=epoch)
        values[role] = policy_values(fqe, policy, init_obs)
        ope[f"fqe_{role}"] = bootstrap_mean(values[role], boot.n_resamples, boot.confidence, seed=cfg.seed).to_dict()
    s = cfg.separation
    sep = separation(values["good"], values["bad"], s.estimator, s.n_bins, s.smoothing, s.grid_points,
                     boot.n_resamples, boot.confidence, cfg.seed)
    rec.metrics({f"sep.{k}": getattr(sep, k) for k in SEPARATION_METRICS})
    rec.metrics({f"ope.{k}.{m}": v for k, est in ope.items() for m, v in est.items()})
    LOG.info("%s: mean good %.3f, mean bad %.3f, difference %.3f [%.3f, %.3f], JS %.4f, KL %.4f", name,
             sep.mean_good, sep.mean_bad, sep.mean_difference, sep.mean_difference_ci_low,
             sep.mean_difference_ci_high, sep.js, sep.kl)
    png = plot_separation(values["good"], values["bad"], sep, cfg.separation, f"{cfg.name}: reward {name}",
                          Path(work_dir) / "separation" / f"{name}.png")
    rec.artifact(str(png))
    entry = {"name": name, "status": "finished", "reused": False, "mlflow_run_id": None, "features": space.columns,
             "weights": reward.weights, "ope": ope, "separation": sep.to_dict(), "ground_truth": None, "error": None,
             "plot": str(png)}
    if cfg.validation.enabled:
        entry.update(_validate_reward(cfg, name, dataset, plan, obs, rewards, work_dir, rec, bars))
    entry["wall_time_s"] = round(time.perf_counter() - started, 2)
    rec.metrics({"wall_time_s": entry["wall_time_s"]})
    return entry


def _validate_reward(cfg, name, dataset, plan, obs, rewards, work_dir, rec, bars) -> dict:
    """Beyond the paper: CQL trained with this reward, rolled out and scored by the env's own reward."""
    train_cfg = cfg.train_for(cfg.validation.train)
    algo = fit_cql(to_mdp_dataset(obs, dataset, rewards), train_cfg, cfg.gamma, cfg.seed,
                   logger_adapter=rec.adapter("cql"), show_progress=bars, label=f"{name} CQL (validation)")
    g = cfg.ground_truth
    gt = rollout(algo, plan.space, g.env, g.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                 max_episode_steps=g.max_episode_steps, reward=None)
    LOG.info("%s validation: CQL with this reward returns %.1f (sd %.1f) in the task", name, gt.return_mean,
             gt.return_std)
    rec.metrics({f"gt.{k}": v for k, v in gt.to_dict().items()})
    policy_dir = Path(work_dir) / "policies" / f"validation-{name}"
    save_policy(algo, plan.space, dataset.schema.action_size, policy_dir)
    rec.artifact(str(policy_dir), artifact_path="policy")
    return {"ground_truth": gt.to_dict(), "policy_dir": str(policy_dir)}


def evaluate_reward(cfg: RewardStudyConfig, name: str, dataset: LoggedDataset, policies: dict,
                    handle: TrackingHandle, work_dir: Path, key: str = "") -> dict:
    """``score_reward`` inside its own MLflow child run (FINISHED, FAILED or KILLED). Raises CandidateFailed."""
    return in_child_run(cfg, name, handle, key,
                        lambda rec: score_reward(cfg, name, dataset, policies, work_dir, rec))
