"""One reward candidate of a reward study as plain functions (no Prefect).

The paper's method (section "Reward Function Selection via Off-Policy Evaluation"): relabel the
logged data with the candidate reward, fit FQE for a good policy pi+ and a bad policy pi- on the
study's state space, and measure how far apart the two distributions of per-initial-state values
are (``separation``). The flow ``rlformulate.flows.reward`` calls these in order.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from rlformulate.data.table import LoggedDataset, to_mdp_dataset
from rlformulate.evaluation.ground_truth import rollout
from rlformulate.files import contained
from rlformulate.formulation.spaces import offline_observations
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
from rlformulate.ope.clusters import resampled_units, row_clusters
from rlformulate.ope.fqe.convergence import check_convergence, convergence_metrics
from rlformulate.ope.fqe.fit import fit_fqe_ensemble
from rlformulate.ope.fqe.inputs import fqe_view
from rlformulate.policies.references import PolicyHandle, load_policy, policy_index
from rlformulate.policies.wrappers import ProjectedPolicy, save_policy
from rlformulate.runs.child_runs import TrackingHandle, in_child_run
from rlformulate.studies.reward.config import RewardStudyConfig
from rlformulate.studies.reward.plan import ROLES, plan_reward_study
from rlformulate.studies.reward.report import plot_separation
from rlformulate.studies.reward.separation import separation
from rlformulate.tracking import NullRecorder
from rlformulate.training.cql import fit_cql
from rlformulate.version import __version__

LOG = logging.getLogger("rlformulate")
SEPARATION_METRICS = ("mean_good", "mean_bad", "mean_difference", "mean_difference_ci_low",
                      "mean_difference_ci_high", "js", "kl", "cohens_d")


def score_reward(cfg: RewardStudyConfig, name: str, dataset: LoggedDataset, policies: dict, work_dir: Path,
                 recorder=None) -> dict:
    """Relabel with reward ``name``, fit FQE for pi+ and pi-, measure their separation (+ validation).

    Returns the candidate's ``result.json`` entry (without MLflow ids). Pure library work.
    """
    rec = recorder or NullRecorder()
    started = time.perf_counter()
    plan = plan_reward_study(cfg, dataset)
    reward, space = plan.rewards[name], plan.space
    bars = cfg.runtime.bars() and cfg.runtime.workers() == 1
    rec.params({"candidate": name, "reward.weights": json.dumps(reward.weights), "state": ",".join(space.columns),
                "good": cfg.good, "bad": cfg.bad, "seed": cfg.seed, "gamma": cfg.gamma,
                "dataset.fingerprint": dataset.fingerprint, "rlformulate.version": __version__,
                **{f"separation.{k}": v for k, v in cfg.separation.model_dump().items()},
                **{f"ope.fqe.{k}": v for k, v in cfg.ope.fqe.model_dump().items()}})
    rewards = reward.relabel(dataset)
    obs = offline_observations(space, dataset.frame, cfg.seed)
    boot = cfg.ope.bootstrap
    clusters = row_clusters(dataset, boot.cluster)
    values, ope, convergence = {}, {}, {}
    for role in ROLES:
        handle = PolicyHandle.from_dict(policies[role]["handle"])
        policy = ProjectedPolicy(load_policy(handle, cfg.seed), policy_index(handle, space))
        policy, fqe_obs, init_obs = fqe_view(cfg.ope.fqe, policy, obs, dataset)  # ope.fqe.standardize, time_feature
        _, curve, fits = fit_fqe_ensemble(policy, fqe_obs, dataset, rewards, cfg.ope.fqe, cfg.gamma, cfg.seed, init_obs,
                                          clusters, logger_adapter=rec.adapter(f"fqe_{role}"), show_progress=bars,
                                          label=f"{name} FQE {role}")  # fits: V(s0) of each fit, (K, n0)
        for epoch, v in enumerate(curve, start=1):
            rec.metrics({f"fqe_{role}.initial_value": v}, step=epoch)
        convergence[role] = check_convergence(curve, cfg.ope.fqe, f"{name} FQE {role}")
        rec.metrics(convergence_metrics(convergence[role], f"fqe_{role}"))
        values[role] = fits.mean(axis=0)  # per initial state, averaged over the ensemble's fits
        ope[f"fqe_{role}"] = bootstrap_ensemble_mean(resampled_units(fits, dataset, clusters), boot.n_resamples,
                                                     boot.confidence, seed=cfg.seed).to_dict()
    s = cfg.separation
    # both policies are valued by FQE at the same initial states (init_obs): paired samples
    sep = separation(values["good"], values["bad"], paired=True, estimator=s.estimator, n_bins=s.n_bins,
                     smoothing=s.smoothing, grid_points=s.grid_points, n_resamples=boot.n_resamples,
                     confidence=boot.confidence, seed=cfg.seed)
    rec.metrics({f"sep.{k}": getattr(sep, k) for k in SEPARATION_METRICS})  # an undefined one (None) is left out
    rec.metrics({f"ope.{k}.{m}": v for k, est in ope.items() for m, v in est.items()})
    LOG.info("%s: mean good %.3f, mean bad %.3f, difference %.3f [%.3f, %.3f], JS %.4f, KL %.4f", name,
             sep.mean_good, sep.mean_bad, sep.mean_difference, sep.mean_difference_ci_low,
             sep.mean_difference_ci_high, sep.js, sep.kl)
    png = plot_separation(values["good"], values["bad"], sep, cfg.separation, f"{cfg.name}: reward {name}",
                          Path(work_dir) / "separation" / f"{name}.png")
    rec.artifact(str(png))
    entry = {"name": name, "status": "finished", "reused": False, "mlflow_run_id": None, "features": space.columns,
             "weights": reward.weights, "ope": ope, "fqe_convergence": convergence, "separation": sep.to_dict(),
             "ground_truth": None, "error": None,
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
    policy_dir = contained(work_dir, "policies", f"validation-{name}")
    save_policy(algo, plan.space, dataset.schema.action_size, policy_dir, dataset.schema.action_labels)
    rec.artifact(str(policy_dir), artifact_path="policy")
    return {"ground_truth": gt.to_dict(), "policy_dir": str(policy_dir)}


def evaluate_reward(cfg: RewardStudyConfig, name: str, dataset: LoggedDataset, policies: dict,
                    handle: TrackingHandle, work_dir: Path, key: str = "") -> dict:
    """``score_reward`` inside its own MLflow child run (FINISHED, FAILED or KILLED). Raises CandidateFailed."""
    return in_child_run(cfg, name, handle, key,
                        lambda rec: score_reward(cfg, name, dataset, policies, work_dir, rec), dataset)
