"""The OPE-quality study as plain functions (no Prefect): plan, behaviour probabilities, one policy.

For each policy: resolve it (or train CQL on a fraction of the data), fit FQE for it on the
study's state space, value it with every registered estimator (percentile-bootstrap intervals
over episodes, the effective sample size for the importance-weighted ones), and roll it out
for the ground truth. The flow in ``flows/ope_quality.py`` calls these in order;
``rlformulate.quality_results`` scores every estimator against the discounted ground truth.

Target policies: ``dm`` values the greedy policy (FQE's own target, and what the rollouts
run); the importance-weighted estimators (is, pdis, wis, wpdis, dr, wdr) value its
epsilon-soft version (``ope.epsilon``), since a greedy policy has no density ratio against
most logged actions. The random policy is uniform for all of them.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from rlformulate import __version__, tracking
from rlformulate.config.load import ConfigError
from rlformulate.config.ope_quality import OPEQualityStudyConfig
from rlformulate.config.study import TableSchemaConfig
from rlformulate.data import LoggedDataset, to_mdp_dataset
from rlformulate.ope.behavior import behavior_probs
from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.estimators import FQEQModel, get_estimator
from rlformulate.ope.intervals import bootstrap_estimator
from rlformulate.ope.policies import EpsilonSoftGreedy
from rlformulate.ope.terms import ImportanceWeightOverflow, effective_sample_size, per_decision_weights
from rlformulate.policies import ProjectedPolicy
from rlformulate.references import PolicyHandle, load_policy, policy_index, resolve_reference
from rlformulate.rewards import RewardFunction, build_reward
from rlformulate.rollout import rollout
from rlformulate.spaces import StateSpace, offline_observations, study_space
from rlformulate.study import NullRecorder, TrackingHandle, in_child_run
from rlformulate.train import fit_fqe
from rlformulate.trained_policy import train_cql_policy

LOG = logging.getLogger("rlformulate")


@dataclass(frozen=True)
class QualityPlan:
    space: StateSpace
    reward: RewardFunction


def _plan(cfg: OPEQualityStudyConfig, schema: TableSchemaConfig) -> QualityPlan:
    space = study_space(cfg.state, schema.features)
    return QualityPlan(space, build_reward(cfg.reward, schema.reward_components))


def plan_quality_study(cfg: OPEQualityStudyConfig, dataset: LoggedDataset) -> QualityPlan:
    """Resolve the state space and the reward against the dataset. Raises ConfigError."""
    return _plan(cfg, dataset.schema)


def _behavior_source(cfg: OPEQualityStudyConfig, schema: TableSchemaConfig) -> str:
    src, logged = cfg.ope.behavior.source, schema.propensity is not None
    if src == "logged" and not logged:
        raise ConfigError("ope.behavior.source: 'logged', but the table has no propensity column "
                          "(schema.propensity is null); use 'model' or 'auto'")
    return "logged" if src == "logged" or (src == "auto" and logged) else "model"


def validate_ope_quality(cfg: OPEQualityStudyConfig) -> str:
    """Check the config against its dataset (or collector) and the references that can be checked now."""
    from rlformulate.validate import check_reference, dataset_schema

    schema, where = dataset_schema(cfg.dataset)
    plan = _plan(cfg, schema)
    source = _behavior_source(cfg, schema)
    for i, p in enumerate(cfg.policies):
        if p.reference:
            check_reference(f"policies[{i}].reference", p.reference, cfg.dataset, schema, plan.space)
    return (f"dataset {where}; state {plan.space.name} {plan.space.columns}; {len(cfg.policies)} policies "
            f"{[p.name for p in cfg.policies]}; estimators {cfg.ope.estimators}; behaviour probabilities {source}")


def _digest(payload: dict, n: int = 24) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:n]


def _write_atomic(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


# ---- behaviour-policy probabilities, once per study ------------------------------------------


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


# ---- the policies ----------------------------------------------------------------------------


def train_policy(cfg: OPEQualityStudyConfig, name: str, dataset: LoggedDataset, plan: QualityPlan,
                 study_dir: Path) -> PolicyHandle:
    """CQL on the study's state space and reward, on ``data_fraction`` of the episodes; reused when saved."""
    return train_cql_policy(name, dataset, plan.space, cfg.state, plan.reward, cfg.train_for(name),
                            cfg.policy(name).train.data_fraction, cfg.gamma, cfg.seed, study_dir, label=name)


def resolve_policy(cfg: OPEQualityStudyConfig, name: str, dataset: LoggedDataset, plan: QualityPlan,
                   study_dir: Path, tracking_uri: str | None = None) -> PolicyHandle:
    """The policy's handle: trained here, or its reference resolved. Raises ConfigError."""
    spec = cfg.policy(name)
    if spec.train is not None:
        return train_policy(cfg, name, dataset, plan, study_dir)
    handle = resolve_reference(spec.reference, dataset, tracking_uri, Path(study_dir) / "references" / name)
    policy_index(handle, plan.space)
    return handle


class UniformPolicy:
    """pi(a | s) = 1 / A: the random policy as an action distribution."""

    def __init__(self, action_size: int):
        self.action_size = int(action_size)

    def action_probs(self, observations: np.ndarray) -> np.ndarray:  # (N, D) -> (N, A)
        return np.full((len(observations), self.action_size), 1.0 / self.action_size)


class _Memo:
    """``fn(observations)`` computed once for the one array every estimator passes (batch.observations)."""

    def __init__(self, fn):
        self.fn, self._obs, self._value = fn, None, None

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        if observations is not self._obs:
            self._obs, self._value = observations, self.fn(observations)
        return self._value


class _CachedQ:
    def __init__(self, q_model):
        self.q_values = _Memo(q_model.q_values)


def target_policies(handle: PolicyHandle, policy, action_size: int, epsilon: float):
    """(greedy, epsilon-soft) target policies of ``policy`` (both uniform for ``random``)."""
    if handle.kind == "random":
        uniform = UniformPolicy(action_size)
        return uniform, uniform
    greedy_actions = _Memo(policy.predict)
    return (EpsilonSoftGreedy(greedy_actions, action_size, 0.0),
            EpsilonSoftGreedy(greedy_actions, action_size, epsilon))


def episode_batch(dataset: LoggedDataset, observations: np.ndarray, rewards: np.ndarray,
                  mu: np.ndarray) -> EpisodeBatch:
    """The logged table as an EpisodeBatch on the study's state space."""
    s, f = dataset.schema, dataset.frame
    return EpisodeBatch.from_arrays(observations, f[s.action].to_numpy(), rewards, mu, f[s.terminal].to_numpy(),
                                    f[s.episode].to_numpy(), s.action_size)


def estimate_all(cfg: OPEQualityStudyConfig, batch: EpisodeBatch, greedy, soft, q_model) -> tuple[dict, dict]:
    """Every configured estimator with its bootstrap interval; ESS and max weight for the IS family.

    Returns ``({estimator: {value, ci_low, ci_high[, ess, max_weight]}}, {estimator: error})``; an
    estimator whose importance weights overflow is reported as an error, not as a number.
    """
    boot = cfg.ope.bootstrap
    ope, errors, weights = {}, {}, None
    for name in cfg.ope.estimators:
        est = get_estimator(name, clip=cfg.ope.clip)
        target = soft if est.importance_weighted else greedy
        try:
            out = bootstrap_estimator(est, batch, target, cfg.gamma, q_model, boot.n_resamples, boot.confidence,
                                      seed=cfg.seed).to_dict()
            if est.importance_weighted:
                if weights is None:  # every IS-family estimator shares the trajectory weights
                    weights = per_decision_weights(batch, soft.action_probs(batch.observations), cfg.ope.clip)[:, -1]
                out.update(ess=effective_sample_size(weights), max_weight=float(weights.max()))
        except ImportanceWeightOverflow as exc:
            errors[name] = str(exc)
            LOG.warning("estimator %s: %s", name, exc)
            continue
        ope[name] = out
    return ope, errors


def policy_key(cfg: OPEQualityStudyConfig, name: str, fingerprint: str, behavior: dict, tracking_uri: str = "") -> str:
    """Stable id of everything a policy's result depends on (its persisted result is reused by it)."""
    spec = cfg.policy(name)
    payload = {
        "study": cfg.name, "dataset": fingerprint, "policy": spec.model_dump(mode="json"),
        "train": cfg.train_for(name).model_dump() if spec.train else None, "state": cfg.state.model_dump(),
        "reward": cfg.reward.model_dump(), "ope": cfg.ope.model_dump(), "gamma": cfg.gamma, "seed": cfg.seed,
        "ground_truth": cfg.ground_truth.model_dump(), "behavior": behavior["key"], "version": __version__,
        "tracking_uri": tracking_uri,
    }
    return _digest(payload)


def describe_quality_study(cfg: OPEQualityStudyConfig, dataset: LoggedDataset, tracking_uri: str, behavior: dict):
    """(policy keys, parent-run params) for ``session.open_session``."""
    plan = plan_quality_study(cfg, dataset)
    keys = {p.name: policy_key(cfg, p.name, dataset.fingerprint, behavior, tracking_uri) for p in cfg.policies}
    params = {"state": ",".join(plan.space.columns), "candidates": ",".join(keys),
              "estimators": ",".join(cfg.ope.estimators), "ope.epsilon": cfg.ope.epsilon, "ope.clip": cfg.ope.clip,
              "behavior.source": behavior["source"]}
    return keys, params


def open_quality_session(cfg: OPEQualityStudyConfig, dataset: LoggedDataset, behavior: dict, tracking_uri: str,
                         artifact_root: str | None, study_dir: Path, flow_run: tuple[str, str] = ("", ""),
                         parent_run_id: str | None = None) -> dict:
    """``session.open_session`` for an OPE-quality study; the behaviour model's log-loss goes to the parent."""
    from rlformulate.session import open_session

    info = open_session(cfg, dataset, tracking_uri, artifact_root, Path(study_dir), flow_run, parent_run_id,
                        describe=partial(describe_quality_study, behavior=behavior))
    metrics = {f"behavior.{k}": behavior[k] for k in ("log_loss", "mean_neg_log_prob") if behavior.get(k) is not None}
    tracking.log_metrics(tracking_uri, info["parent_run_id"], metrics)
    return info


# ---- one policy ------------------------------------------------------------------------------


def score_policy(cfg: OPEQualityStudyConfig, name: str, dataset: LoggedDataset, behavior: dict, study_dir: Path,
                 tracking_uri: str | None = None, recorder=None) -> dict:
    """Resolve (or train) the policy, fit FQE for it, run every estimator, roll it out.

    Returns the policy's ``result.json`` entry (without MLflow ids). Pure library work.
    """
    rec = recorder or NullRecorder()
    started = time.perf_counter()
    plan = plan_quality_study(cfg, dataset)
    space, action_size = plan.space, dataset.schema.action_size
    bars = cfg.runtime.show_progress and cfg.runtime.workers() == 1
    handle = resolve_policy(cfg, name, dataset, plan, study_dir, tracking_uri)
    rec.params({"candidate": name, "reference": handle.reference, "policy.kind": handle.kind,
                "policy.features": ",".join(handle.features), "policy.fingerprint": handle.fingerprint,
                "state": ",".join(space.columns), "seed": cfg.seed, "gamma": cfg.gamma,
                "dataset.fingerprint": dataset.fingerprint, "rlformulate.version": __version__,
                "behavior.source": behavior["source"], "ope.epsilon": cfg.ope.epsilon, "ope.clip": cfg.ope.clip,
                **{f"policy.{k}": v for k, v in handle.source.items() if k in ("data_fraction", "episodes")},
                **{f"ope.fqe.{k}": v for k, v in cfg.ope.fqe.model_dump().items()}})
    policy = ProjectedPolicy(load_policy(handle, cfg.seed), policy_index(handle, space))
    rewards = plan.reward.relabel(dataset)
    obs = offline_observations(space, dataset.frame, cfg.seed)
    init_obs = obs[dataset.initial_rows()]
    fqe, curve = fit_fqe(policy, to_mdp_dataset(obs, dataset, rewards), cfg.ope.fqe, cfg.gamma, cfg.seed, init_obs,
                         logger_adapter=rec.adapter("fqe"), show_progress=bars, label=f"{name} FQE")
    for epoch, v in enumerate(curve, start=1):
        rec.metrics({"fqe.initial_value": v}, step=epoch)
    batch = episode_batch(dataset, obs, rewards, np.load(behavior["path"]))
    greedy, soft = target_policies(handle, policy, action_size, cfg.ope.epsilon)
    ope, errors = estimate_all(cfg, batch, greedy, soft, _CachedQ(FQEQModel(fqe, action_size)))
    rec.metrics({f"ope.{e}.{k}": v for e, d in ope.items() for k, v in d.items() if v is not None})
    for e, d in ope.items():
        ess = f", ESS {d['ess']:.1f} of {batch.n_episodes}" if "ess" in d else ""
        LOG.info("%s OPE %s: %.2f [%.2f, %.2f]%s", name, e, d["value"], d["ci_low"], d["ci_high"], ess)
    entry = {"name": name, "status": "finished", "reused": False, "mlflow_run_id": None,
             "features": list(handle.features), "reference": handle.reference, "policy": handle.to_dict(),
             "ope": ope, "ope_errors": errors, "fqe_curve": curve, "ground_truth": None, "error": None}
    if cfg.ground_truth.enabled:
        g = cfg.ground_truth
        gt = rollout(policy, space, g.env, g.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                     max_episode_steps=g.max_episode_steps, reward=plan.reward)
        LOG.info("%s ground truth: %d episodes, return %.1f (sd %.1f), discounted %.2f", name, gt.episodes,
                 gt.return_mean, gt.return_std, gt.discounted_mean)
        rec.metrics({f"gt.{k}": v for k, v in gt.to_dict().items()})
        entry["ground_truth"] = gt.to_dict()
    entry["wall_time_s"] = round(time.perf_counter() - started, 2)
    rec.metrics({"wall_time_s": entry["wall_time_s"]})
    return entry


def evaluate_policy(cfg: OPEQualityStudyConfig, name: str, dataset: LoggedDataset, behavior: dict,
                    handle: TrackingHandle, study_dir: Path, key: str = "") -> dict:
    """``score_policy`` inside its own MLflow child run (FINISHED, FAILED or KILLED). Raises CandidateFailed."""
    return in_child_run(cfg, name, handle, key, lambda rec: score_policy(
        cfg, name, dataset, behavior, study_dir, handle.tracking_uri, rec))
