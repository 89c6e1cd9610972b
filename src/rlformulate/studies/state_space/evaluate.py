"""One candidate of a state-space study as plain functions (no Prefect).

``score_candidate`` trains CQL on the candidate's space, scores it with FQE on the union space and
rolls it out; ``evaluate_candidate`` does so inside the candidate's MLflow child run. The flow
``rlformulate.flows.state_space`` calls these in the paper's order; tests call them directly.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from rlformulate.child_runs import TrackingHandle, in_child_run
from rlformulate.data import LoggedDataset, to_mdp_dataset
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
from rlformulate.plotting import plot_utilization
from rlformulate.policies import ProjectedPolicy, RandomPolicy, save_policy
from rlformulate.records import contained
from rlformulate.rollout import rollout
from rlformulate.spaces import StateSpace, offline_observations, projection_indices
from rlformulate.studies.state_space.config import StudyConfig
from rlformulate.studies.state_space.plan import plan_study
from rlformulate.tracking import NullRecorder
from rlformulate.train import check_convergence, convergence_metrics, fit_cql, fit_fqe_ensemble
from rlformulate.utilization import state_utilization
from rlformulate.version import __version__

LOG = logging.getLogger("rlformulate")


def _candidate_params(cfg: StudyConfig, space: StateSpace, dataset: LoggedDataset, train_cfg) -> dict:
    return {
        "candidate": space.name,
        "features": ",".join(space.columns),
        "n_features": space.dim,
        "derived": json.dumps([d.spec.model_dump() for d in space.derived]),
        "seed": cfg.seed,
        "gamma": cfg.gamma,
        "reward": cfg.reward.name,
        "dataset.fingerprint": dataset.fingerprint,
        "dataset.n_transitions": dataset.n_transitions,
        "rlformulate.version": __version__,
        **{f"train.{k}": v for k, v in train_cfg.model_dump().items()},
        **{f"ope.fqe.{k}": v for k, v in cfg.ope.fqe.model_dump().items()},
    }


def score_candidate(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    policy_dir: Path,
    recorder=None,  # MLflowRecorder-like; NullRecorder when None
) -> dict:
    """Train CQL on the candidate's space, score it with FQE on the union, roll it out.

    Returns the candidate's ``result.json`` entry (without MLflow ids). Pure library work.
    """
    rec = recorder or NullRecorder()
    plan = plan_study(cfg, dataset)
    space = plan.spaces[name]
    train_cfg = cfg.train_for(name)
    started = time.perf_counter()
    # d3rlpy's own bars are readable with one worker only; otherwise epoch lines are logged
    bars = cfg.runtime.bars() and cfg.runtime.workers() == 1
    rec.params(_candidate_params(cfg, space, dataset, train_cfg))
    rewards = plan.reward.relabel(dataset)
    obs = offline_observations(space, dataset.frame, cfg.seed)
    baseline = next(c for c in cfg.candidates if c.name == name).policy == "random"
    if baseline:
        algo = RandomPolicy(dataset.schema.action_size, cfg.seed)
    else:
        algo = fit_cql(
            to_mdp_dataset(obs, dataset, rewards), train_cfg, cfg.gamma, cfg.seed,
            logger_adapter=rec.adapter("cql"), show_progress=bars, label=f"{name} CQL",
        )
    union_obs = offline_observations(plan.union, dataset.frame, cfg.seed)
    init_obs = union_obs[dataset.initial_rows()]
    policy = ProjectedPolicy(algo, projection_indices(space, plan.union))
    fqe, curve, fits = fit_fqe_ensemble(
        policy, union_obs, dataset, rewards, cfg.ope.fqe, cfg.gamma, cfg.seed, init_obs,
        logger_adapter=rec.adapter("fqe"), show_progress=bars, label=f"{name} FQE",
    )  # fits: V(s0) of each of the ope.fqe.ensemble fits, (K, n0)
    for epoch, v in enumerate(curve, start=1):
        rec.metrics({"fqe.initial_value": v}, step=epoch)
    convergence = check_convergence(curve, cfg.ope.fqe, f"{name} FQE")
    rec.metrics(convergence_metrics(convergence))
    values = fits.mean(axis=0)
    boot = cfg.ope.bootstrap
    est = bootstrap_ensemble_mean(fits, boot.n_resamples, boot.confidence, seed=cfg.seed)
    rec.metrics({f"ope.fqe.{k}": v for k, v in est.to_dict().items()})
    LOG.info("%s OPE (FQE on the union space): %.2f [%.2f, %.2f] over %d initial states", name,
             est.value, est.ci_low, est.ci_high, len(values))
    entry = {
        "name": name, "status": "finished", "reused": False, "mlflow_run_id": None,
        "features": space.columns, "ope": {"fqe": est.to_dict()}, "ground_truth": None, "error": None,
        "fqe_convergence": convergence,
    }
    if cfg.ground_truth.enabled:
        g = cfg.ground_truth
        gt = rollout(algo, space, g.env, g.episodes, cfg.gamma, g.seed, n_envs=g.n_envs,
                     max_episode_steps=g.max_episode_steps, reward=plan.reward)
        LOG.info("%s ground truth: %d episodes, return %.1f (sd %.1f), discounted %.2f", name,
                 gt.episodes, gt.return_mean, gt.return_std, gt.discounted_mean)
        rec.metrics({f"gt.{k}": v for k, v in gt.to_dict().items()})
        entry["ground_truth"] = gt.to_dict()
    if not baseline:
        su = state_utilization(algo, obs[: min(len(obs), 2048)], space.columns, dataset.schema.features, cfg.seed)
        entry["state_utilization"] = su
        rec.metrics({f"su.{g}": v for g, v in su["groups"].items()})
        rec.figure(plot_utilization(su, name), "state_utilization.png")
    save_policy(algo, space, dataset.schema.action_size, policy_dir, dataset.schema.action_labels)
    rec.artifact(str(policy_dir), artifact_path="policy")
    entry["policy_dir"] = str(policy_dir)
    entry["wall_time_s"] = round(time.perf_counter() - started, 2)
    rec.metrics({"wall_time_s": entry["wall_time_s"]})
    return entry


def evaluate_candidate(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    handle: TrackingHandle,
    work_dir: Path,
    key: str = "",
) -> dict:
    """``score_candidate`` inside its own MLflow child run of the study's parent run."""
    policy_dir = contained(work_dir, "policies", f"{name}-{key[:12]}" if key else name)
    return in_child_run(cfg, name, handle, key, lambda rec: score_candidate(cfg, name, dataset, policy_dir, rec),
                        dataset)
