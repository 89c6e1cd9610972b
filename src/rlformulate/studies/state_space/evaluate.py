"""One candidate of a state-space study as plain functions (no Prefect).

``train_candidate`` trains CQL on the candidate's space and saves the policy; ``assess_candidate``
scores it with FQE on the union space and rolls it out (``score_candidate`` does both).
``train_in_child_run`` and ``assess_in_child_run`` do each inside the candidate's MLflow child run,
as two tasks of ``rlformulate.flows.state_space``; tests call them directly.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

from rlformulate.data.table import LoggedDataset, to_mdp_dataset
from rlformulate.evaluation.ground_truth import rollout
from rlformulate.evaluation.utilization import state_utilization
from rlformulate.files import contained
from rlformulate.formulation.spaces import (
    StateSpace,
    offline_observations,
    projection_indices,
)
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
from rlformulate.ope.clusters import resampled_units, row_clusters
from rlformulate.ope.fqe.convergence import check_convergence, convergence_metrics
from rlformulate.ope.fqe.fit import fit_fqe_ensemble
from rlformulate.ope.fqe.inputs import fqe_view
from rlformulate.ope.fqe.select import select_fqe_setting
from rlformulate.ope.replicates import paired_replicates
from rlformulate.plotting import plot_utilization
from rlformulate.policies.wrappers import ProjectedPolicy, RandomPolicy, save_policy
from rlformulate.runs.child_runs import TrackingHandle, in_child_run, run_info_or_none
from rlformulate.studies.state_space.config import StudyConfig
from rlformulate.studies.state_space.plan import plan_study
from rlformulate.tracking import NullRecorder
from rlformulate.tracking.registry import load_checked_policy
from rlformulate.training.cql import fit_cql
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


def train_candidate(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    policy_dir: Path,
    recorder=None,  # MLflowRecorder-like; NullRecorder when None
) -> dict:
    """The first half of a candidate: CQL on the candidate's space, saved as a policy in ``policy_dir``.

    The random baseline trains nothing (its directory says ``"policy": "random"``). Returns
    ``{"policy_dir", "train_seconds"}``, what ``assess_candidate`` starts from. Pure library work.
    """
    rec = recorder or NullRecorder()
    plan = plan_study(cfg, dataset)
    space = plan.spaces[name]
    train_cfg = cfg.train_for(name)
    started = time.perf_counter()
    rec.params(_candidate_params(cfg, space, dataset, train_cfg))
    if is_baseline(cfg, name):
        algo = RandomPolicy(dataset.schema.action_size, cfg.seed)
    else:
        obs = offline_observations(space, dataset.frame, cfg.seed)
        algo = fit_cql(
            to_mdp_dataset(obs, dataset, plan.reward.relabel(dataset)), train_cfg, cfg.gamma, cfg.seed,
            logger_adapter=rec.adapter("cql"), show_progress=_bars(cfg), label=f"{name} CQL",
        )
    save_policy(algo, space, dataset.schema.action_size, policy_dir, dataset.schema.action_labels)
    rec.artifact(str(policy_dir), artifact_path="policy")
    return {"policy_dir": str(policy_dir), "train_seconds": round(time.perf_counter() - started, 2)}


def assess_candidate(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    trained: dict,
    recorder=None,  # MLflowRecorder-like; NullRecorder when None
) -> dict:
    """The second half: the policy ``train_candidate`` saved, scored with FQE on the union space and rolled out.

    Returns the candidate's ``result.json`` entry (without MLflow ids), with ``fqe_replicates``: B
    paired bootstrap replicates of its FQE value (``rlformulate.ope.replicates``), from which the
    fan-in computes P(best) and which it leaves out of ``result.json``. Pure library work.
    """
    rec = recorder or NullRecorder()
    plan = plan_study(cfg, dataset)
    space = plan.spaces[name]
    started = time.perf_counter()
    baseline = is_baseline(cfg, name)
    algo = RandomPolicy(dataset.schema.action_size, cfg.seed) if baseline else load_checked_policy(trained["policy_dir"])[1]
    rewards = plan.reward.relabel(dataset)
    union_obs = offline_observations(plan.union, dataset.frame, cfg.seed)
    own_columns = projection_indices(space, plan.union)
    # FQE reads the union space (standardized, with the step: ope.fqe.standardize, time_feature); the policy its own
    policy, fqe_obs, init_obs = fqe_view(cfg.ope.fqe, ProjectedPolicy(algo, own_columns), union_obs, dataset)
    fqe_cfg, selection = cfg.ope.fqe, None
    if fqe_cfg.select is not None:  # FQE's settings for this policy, chosen from the data (held-out episodes)
        fqe_cfg, selection = select_fqe_setting(policy, fqe_obs, dataset, rewards, fqe_cfg, cfg.gamma, cfg.seed,
                                                label=f"{name} FQE")
        rec.params(selection.params())
        rec.metrics(selection.metrics())
    clusters = row_clusters(dataset, cfg.ope.bootstrap.cluster)
    fqe, curve, fits = fit_fqe_ensemble(
        policy, fqe_obs, dataset, rewards, fqe_cfg, cfg.gamma, cfg.seed, init_obs, clusters,
        logger_adapter=rec.adapter("fqe"), show_progress=_bars(cfg), label=f"{name} FQE",
    )  # fits: V(s0) of each of the ope.fqe.ensemble fits, (K, n0)
    for epoch, v in enumerate(curve, start=1):
        rec.metrics({"fqe.initial_value": v}, step=epoch)
    convergence = check_convergence(curve, fqe_cfg, f"{name} FQE")
    rec.metrics(convergence_metrics(convergence))
    units = resampled_units(fits, dataset, clusters)  # initial states, or the clusters' means
    boot = cfg.ope.bootstrap
    est = bootstrap_ensemble_mean(units, boot.n_resamples, boot.confidence, seed=cfg.seed)
    rec.metrics({f"ope.fqe.{k}": v for k, v in est.to_dict().items()})
    LOG.info("%s OPE (FQE on the union space): %.2f [%.2f, %.2f] over %d %s", name, est.value, est.ci_low,
             est.ci_high, units.shape[1], "initial states" if clusters is None else f"clusters ({boot.cluster})")
    entry = {
        "name": name, "status": "finished", "reused": False, "mlflow_run_id": None,
        "features": space.columns, "ope": {"fqe": est.to_dict()}, "ground_truth": None, "error": None,
        "fqe_convergence": convergence,
        **({"fqe_select": selection.to_dict()} if selection is not None else {}),
        # paired with every other candidate's (the study seed's indices): P(best) at fan-in, not kept in result.json
        "fqe_replicates": paired_replicates(units, boot.p_best_replicates, cfg.seed).to_dict(),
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
        obs = union_obs[:2048, own_columns]  # the space's own observations (tests/formulation/test_spaces.py)
        su = state_utilization(algo, obs, space.columns, dataset.schema.features, cfg.seed)
        entry["state_utilization"] = su
        rec.metrics({f"su.{g}": v for g, v in su["groups"].items()})
        rec.figure(plot_utilization(su, name), "state_utilization.png")
    entry["policy_dir"] = trained["policy_dir"]
    entry["wall_time_s"] = round(trained.get("train_seconds", 0.0) + time.perf_counter() - started, 2)
    rec.metrics({"wall_time_s": entry["wall_time_s"]})
    return entry


def score_candidate(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    policy_dir: Path,
    recorder=None,  # MLflowRecorder-like; NullRecorder when None
) -> dict:
    """Both halves in one call: train CQL on the candidate's space, score it with FQE on the union, roll it out.

    The flow runs the halves as two tasks (so a worker that has finished its CQL fit starts another
    candidate's FQE instead of idling); this is the same work for a library user or a test.
    """
    rec = recorder or NullRecorder()
    return assess_candidate(cfg, name, dataset, train_candidate(cfg, name, dataset, policy_dir, rec), rec)


def is_baseline(cfg: StudyConfig, name: str) -> bool:
    """The candidate is the uniform random baseline (``policy: random``): nothing to train or load."""
    return next(c for c in cfg.candidates if c.name == name).policy == "random"


def _bars(cfg: StudyConfig) -> bool:
    """d3rlpy's own bars are readable with one worker only; otherwise epoch lines are logged."""
    return cfg.runtime.bars() and cfg.runtime.workers() == 1


def train_in_child_run(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    handle: TrackingHandle,
    work_dir: Path,
    key: str = "",
    train_key: str = "",  # plan.training_key: names the policy's directory (default: ``key``)
) -> dict:
    """``train_candidate`` in the candidate's new MLflow child run, which stays RUNNING for ``assess_in_child_run``.

    The run is tagged with the candidate's ``key``; the policy is saved under its ``train_key``, which
    does not change with the OPE settings. Returns ``train_candidate``'s record with the run's id
    (``mlflow_run_id``); raises CandidateFailed.
    """
    policy_key = train_key or key
    policy_dir = contained(work_dir, "policies", f"{name}-{policy_key[:12]}" if policy_key else name)
    return in_child_run(cfg, name, handle, key, lambda rec: train_candidate(cfg, name, dataset, policy_dir, rec),
                        dataset, keep_open=True)


def assess_in_child_run(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    handle: TrackingHandle,
    trained: dict,
    key: str = "",
) -> dict:
    """``assess_candidate`` in the child run its training opened, which it ends; returns the candidate's entry.

    A training reused from an execution under another parent run, from a run of other OPE settings
    (its ``rlformulate.key`` tag is not ``key``), or whose run is gone, gets a new child run here,
    tagged ``rlformulate.trained_in`` with the training's run, with the candidate's params.
    """
    run_id = trained.get("mlflow_run_id")
    info = run_info_or_none(handle.tracking_uri, run_id)
    work = partial(assess_candidate, cfg, name, dataset, trained)
    if (info is None or info["tags"].get("mlflow.parentRunId") != handle.parent_run_id
            or info["tags"].get("rlformulate.key", key) != key):
        handle = replace(handle, tags=(*handle.tags, ("rlformulate.trained_in", run_id or "")))
        run_id = None
        work = partial(_with_params, cfg, name, dataset, work)
    return in_child_run(cfg, name, handle, key, work, dataset, run_id=run_id)


def _with_params(cfg: StudyConfig, name: str, dataset: LoggedDataset, work, rec) -> dict:
    """``work(rec)`` in a new child run of a reused training: first what its training run logged (params, policy)."""
    rec.params(_candidate_params(cfg, plan_study(cfg, dataset).spaces[name], dataset, cfg.train_for(name)))
    entry = work(rec)
    rec.artifact(entry["policy_dir"], artifact_path="policy")
    return entry
