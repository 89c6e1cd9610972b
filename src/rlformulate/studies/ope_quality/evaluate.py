"""One policy of an OPE-quality study as plain functions (no Prefect).

For each policy: resolve it (or train CQL on a fraction of the data), fit FQE for it on the
study's state space, value it with every registered estimator (percentile-bootstrap intervals
over episodes, the effective sample size for the importance-weighted ones), and roll it out
for the ground truth. The flow ``rlformulate.flows.ope_quality`` calls these in order;
``results`` scores every estimator against the discounted ground truth.

Target policies: ``dm`` values the greedy policy (FQE's own target, and what the rollouts
run); the importance-weighted estimators (is, pdis, wis, wpdis, dr, wdr) value its
epsilon-soft version (``ope.epsilon``), since a greedy policy has no density ratio against
most logged actions. The random policy is uniform for all of them.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from rlformulate.data.table import LoggedDataset, to_mdp_dataset
from rlformulate.evaluation.ground_truth import rollout
from rlformulate.formulation.spaces import offline_observations
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
from rlformulate.ope.clusters import resampled_units, row_clusters
from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.estimators import get_estimator
from rlformulate.ope.fqe.convergence import check_convergence, convergence_metrics
from rlformulate.ope.fqe.fit import fit_fqe, fit_fqe_ensemble
from rlformulate.ope.fqe.qmodel import FQEQModel
from rlformulate.ope.intervals import bootstrap_estimator
from rlformulate.ope.targets import EpsilonSoftGreedy
from rlformulate.ope.terms import (
    ImportanceWeightOverflow,
    effective_sample_size,
    per_decision_weights,
)
from rlformulate.policies.references import (
    PolicyHandle,
    load_policy,
    policy_index,
    resolve_reference,
)
from rlformulate.policies.trained import train_cql_policy
from rlformulate.policies.wrappers import EpsilonSoftPolicy, ProjectedPolicy
from rlformulate.runs.child_runs import TrackingHandle, in_child_run
from rlformulate.studies.ope_quality.config import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.plan import QualityPlan, plan_quality_study
from rlformulate.tracking import NullRecorder
from rlformulate.version import __version__

LOG = logging.getLogger("rlformulate")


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


def soft_q_model(cfg: OPEQualityStudyConfig, name: str, handle: PolicyHandle, policy, obs: np.ndarray,
                 dataset: LoggedDataset, rewards: np.ndarray, init_obs: np.ndarray, rec, bars: bool):
    """Q of the epsilon-soft target, for DR and WDR: FQE with the expected target over pi_eps(a'|s').

    None when no configured estimator needs it (or the policy is the uniform one, whose greedy and
    soft versions are the same policy).
    """
    needs = any(get_estimator(e).importance_weighted and get_estimator(e).needs_q_model for e in cfg.ope.estimators)
    if not needs or handle.kind == "random" or cfg.ope.epsilon == 0:
        return None
    soft = EpsilonSoftPolicy(policy, dataset.schema.action_size, cfg.ope.epsilon, cfg.seed)
    fqe, curve = fit_fqe(soft, to_mdp_dataset(obs, dataset, rewards), cfg.ope.fqe, cfg.gamma, cfg.seed, init_obs,
                         logger_adapter=rec.adapter("fqe_soft"), show_progress=bars, label=f"{name} FQE (soft)")
    for epoch, v in enumerate(curve, start=1):
        rec.metrics({"fqe_soft.initial_value": v}, step=epoch)
    rec.metrics(convergence_metrics(check_convergence(curve, cfg.ope.fqe, f"{name} FQE (soft)"), "fqe_soft"))
    return _CachedQ(FQEQModel(fqe, dataset.schema.action_size))


def estimate_all(cfg: OPEQualityStudyConfig, batch: EpisodeBatch, greedy, soft, q_model,
                 q_soft=None) -> tuple[dict, dict]:
    """Every configured estimator with its bootstrap interval; ESS and max weight for the IS family.

    ``q_model`` is the greedy target's FQE (dm); ``q_soft`` the epsilon-soft target's (dr, wdr), which
    defaults to ``q_model``.

    Returns ``({estimator: {value, ci_low, ci_high[, ess, max_weight]}}, {estimator: error})``; an
    estimator whose importance weights overflow is reported as an error, not as a number.
    """
    boot = cfg.ope.bootstrap
    ope, errors, weights = {}, {}, None
    for name in cfg.ope.estimators:
        est = get_estimator(name, clip=cfg.ope.clip)
        target = soft if est.importance_weighted else greedy
        try:
            q = (q_soft or q_model) if est.importance_weighted else q_model
            out = bootstrap_estimator(est, batch, target, cfg.gamma, q, boot.n_resamples, boot.confidence,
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


# ---- one policy ------------------------------------------------------------------------------


def score_policy(cfg: OPEQualityStudyConfig, name: str, dataset: LoggedDataset, behavior: dict, study_dir: Path,
                 tracking_uri: str | None = None, recorder=None) -> dict:
    """Resolve (or train) the policy, fit FQE for it, run every estimator, roll it out.

    FQE is fitted ``ope.fqe.ensemble`` times for the greedy target (dm's interval then holds the fits'
    spread), and once more for the epsilon-soft target when dr or wdr is configured. Returns the policy's ``result.json`` entry (without MLflow ids). Pure library work.
    """
    rec = recorder or NullRecorder()
    started = time.perf_counter()
    plan = plan_quality_study(cfg, dataset)
    space, action_size = plan.space, dataset.schema.action_size
    bars = cfg.runtime.bars() and cfg.runtime.workers() == 1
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
    clusters = row_clusters(dataset, cfg.ope.bootstrap.cluster)
    fqe, curve, fits = fit_fqe_ensemble(policy, obs, dataset, rewards, cfg.ope.fqe, cfg.gamma, cfg.seed, init_obs,
                                        clusters, logger_adapter=rec.adapter("fqe"), show_progress=bars,
                                        label=f"{name} FQE")
    for epoch, v in enumerate(curve, start=1):
        rec.metrics({"fqe.initial_value": v}, step=epoch)
    convergence = check_convergence(curve, cfg.ope.fqe, f"{name} FQE")
    rec.metrics(convergence_metrics(convergence))
    batch = episode_batch(dataset, obs, rewards, np.load(behavior["path"]))
    greedy, soft = target_policies(handle, policy, action_size, cfg.ope.epsilon)
    q_greedy = _CachedQ(FQEQModel(fqe, action_size))
    q_soft = soft_q_model(cfg, name, handle, policy, obs, dataset, rewards, init_obs, rec, bars) or q_greedy
    ope, errors = estimate_all(cfg, batch, greedy, soft, q_greedy, q_soft)
    if fits.shape[0] > 1 and "dm" in ope:  # the ensemble's interval holds FQE's fitting error too
        boot = cfg.ope.bootstrap
        ope["dm"] = bootstrap_ensemble_mean(resampled_units(fits, dataset, clusters), boot.n_resamples,
                                            boot.confidence, seed=cfg.seed).to_dict()
    rec.metrics({f"ope.{e}.{k}": v for e, d in ope.items() for k, v in d.items() if v is not None})
    for e, d in ope.items():
        ess = f", ESS {d['ess']:.1f} of {batch.n_episodes}" if "ess" in d else ""
        LOG.info("%s OPE %s: %.2f [%.2f, %.2f]%s", name, e, d["value"], d["ci_low"], d["ci_high"], ess)
    entry = {"name": name, "status": "finished", "reused": False, "mlflow_run_id": None,
             "features": list(handle.features), "reference": handle.reference, "policy": handle.to_dict(),
             "ope": ope, "ope_errors": errors, "fqe_curve": curve,
             "fqe_convergence": convergence, "ground_truth": None, "error": None}
    if cfg.ground_truth.enabled:
        g = cfg.ground_truth
        gt = rollout(policy, space, g.env, g.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                     max_episode_steps=g.max_episode_steps, reward=plan.reward)
        LOG.info("%s ground truth: %d episodes, return %.1f (sd %.1f), discounted %.2f", name, gt.episodes,
                 gt.return_mean, gt.return_std, gt.discounted_mean)
        rec.metrics({f"gt.{k}": v for k, v in gt.to_dict().items()})
        entry["ground_truth"] = gt.to_dict()
        if any(get_estimator(e).importance_weighted for e in cfg.ope.estimators):
            entry["ground_truth_soft"] = soft_truth(cfg, handle, policy, space, plan, action_size, entry, rec)
    entry["wall_time_s"] = round(time.perf_counter() - started, 2)
    rec.metrics({"wall_time_s": entry["wall_time_s"]})
    return entry


def soft_truth(cfg: OPEQualityStudyConfig, handle: PolicyHandle, policy, space, plan: QualityPlan, action_size: int,
               entry: dict, rec) -> dict:
    """The truth of the epsilon-soft target the IS family estimates: its own rollouts (uniform stays uniform)."""
    if handle.kind == "random":
        return entry["ground_truth"]
    g = cfg.ground_truth
    gt = rollout(EpsilonSoftPolicy(policy, action_size, cfg.ope.epsilon, cfg.seed), space, g.env, g.episodes,
                 cfg.gamma, g.seed, n_envs=g.n_envs, max_episode_steps=g.max_episode_steps, reward=plan.reward)
    LOG.info("%s ground truth of its %g-soft version: return %.1f (sd %.1f), discounted %.2f", entry["name"],
             cfg.ope.epsilon, gt.return_mean, gt.return_std, gt.discounted_mean)
    rec.metrics({f"gt_soft.{k}": v for k, v in gt.to_dict().items()})
    return gt.to_dict()


def evaluate_policy(cfg: OPEQualityStudyConfig, name: str, dataset: LoggedDataset, behavior: dict,
                    handle: TrackingHandle, study_dir: Path, key: str = "") -> dict:
    """``score_policy`` inside its own MLflow child run (FINISHED, FAILED or KILLED). Raises CandidateFailed."""
    return in_child_run(cfg, name, handle, key, lambda rec: score_policy(
        cfg, name, dataset, behavior, study_dir, handle.tracking_uri, rec), dataset)
