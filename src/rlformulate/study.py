"""The state-space study as plain functions (no Prefect): plan, evaluate one candidate, summarize.

The Prefect flow in ``flows/state_space.py`` calls these in the paper's order; tests call them
directly.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path


from rlformulate import __version__, tracking
from rlformulate.config.study import StudyConfig
from rlformulate.data import LoggedDataset, to_mdp_dataset
from rlformulate.ope.bootstrap import bootstrap_mean
from rlformulate.policies import ProjectedPolicy, RandomPolicy
from rlformulate.report import plot_utilization
from rlformulate.utilization import state_utilization
from rlformulate.rewards import RewardFunction, build_reward
from rlformulate.rollout import rollout
from rlformulate.spaces import StateSpace, build_space, offline_observations, projection_indices, union_space
from rlformulate.train import fit_cql, fit_fqe, initial_state_values


LOG = logging.getLogger("rlformulate")


@dataclass(frozen=True)
class StudyPlan:
    spaces: dict[str, StateSpace]
    union: StateSpace
    reward: RewardFunction


@dataclass(frozen=True)
class TrackingHandle:
    """What a worker needs to write to MLflow: plain strings, safe to pass between tasks."""

    tracking_uri: str
    experiment_id: str
    parent_run_id: str


class CandidateFailed(RuntimeError):
    """A candidate's training or evaluation failed; carries its MLflow run id."""

    def __init__(self, candidate: str, message: str, mlflow_run_id: str | None):
        super().__init__(f"{candidate}: {message}")
        self.candidate = candidate
        self.error = message
        self.mlflow_run_id = mlflow_run_id

    def __reduce__(self):
        return (CandidateFailed, (self.candidate, self.error, self.mlflow_run_id))


def plan_study(cfg: StudyConfig, dataset: LoggedDataset) -> StudyPlan:
    """Resolve candidates, their union and the reward against the dataset. Raises ConfigError."""
    groups = dataset.schema.features
    spaces = {c.name: build_space(c, groups, i) for i, c in enumerate(cfg.candidates)}
    union = union_space(list(spaces.values()), dataset.feature_names)
    reward = build_reward(cfg.reward, dataset.schema.reward_components)
    return StudyPlan(spaces, union, reward)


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


class NullRecorder:
    """Records nothing: the library used directly, without MLflow."""

    def params(self, params) -> None: ...

    def metrics(self, metrics, step: int = 0) -> None: ...

    def adapter(self, prefix: str):
        import d3rlpy

        return d3rlpy.logging.NoopAdapterFactory()

    def artifact(self, local_path: str, artifact_path: str | None = None) -> None: ...

    def figure(self, fig, artifact_file: str) -> None: ...


def candidate_key(cfg: StudyConfig, name: str, fingerprint: str, tracking_uri: str = "") -> str:
    """Stable id of everything a candidate's result depends on.

    Study name, dataset fingerprint, the candidate's spec, its training and OPE config, reward, gamma,
    seed, ground-truth settings and the package version. Same key, same result: a finished
    candidate with this key is reused instead of retrained.
    """
    cand = next(c for c in cfg.candidates if c.name == name)
    payload = {
        "study": cfg.name, "dataset": fingerprint, "candidate": cand.model_dump(mode="json"), "train": cfg.train_for(name).model_dump(),
        "ope": cfg.ope.model_dump(), "reward": cfg.reward.model_dump(), "gamma": cfg.gamma, "seed": cfg.seed,
        "ground_truth": cfg.ground_truth.model_dump(), "version": __version__, "tracking_uri": tracking_uri,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]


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
    bars = cfg.runtime.show_progress and cfg.runtime.workers() == 1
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
    fqe, curve = fit_fqe(
        policy, to_mdp_dataset(union_obs, dataset, rewards), cfg.ope.fqe, cfg.gamma, cfg.seed, init_obs,
        logger_adapter=rec.adapter("fqe"), show_progress=bars, label=f"{name} FQE",
    )
    for epoch, v in enumerate(curve, start=1):
        rec.metrics({"fqe.initial_value": v}, step=epoch)
    values = initial_state_values(fqe, init_obs)
    boot = cfg.ope.bootstrap
    est = bootstrap_mean(values, boot.n_resamples, boot.confidence, seed=cfg.seed)
    rec.metrics({f"ope.fqe.{k}": v for k, v in est.to_dict().items()})
    LOG.info("%s OPE (FQE on the union space): %.2f [%.2f, %.2f] over %d initial states", name,
             est.value, est.ci_low, est.ci_high, len(values))
    entry = {
        "name": name, "status": "finished", "reused": False, "mlflow_run_id": None,
        "features": space.columns, "ope": {"fqe": est.to_dict()}, "ground_truth": None, "error": None,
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
    save_policy(algo, space, dataset.schema.action_size, policy_dir)
    rec.artifact(str(policy_dir), artifact_path="policy")
    entry["policy_dir"] = str(policy_dir)
    entry["wall_time_s"] = round(time.perf_counter() - started, 2)
    rec.metrics({"wall_time_s": entry["wall_time_s"]})
    return entry


def in_child_run(cfg, name: str, handle: TrackingHandle, key: str, work) -> dict:
    """Run ``work(recorder)`` inside the candidate's own MLflow child run of the parent run.

    The child run ends FINISHED, FAILED (error attached as the tag ``rlformulate.error``) or
    KILLED (Ctrl-C). Returns the candidate's entry with its run id; raises CandidateFailed.
    Shared by every study kind.
    """
    uri = handle.tracking_uri
    run_id = tracking.start_run(
        uri, handle.experiment_id, run_name=f"{cfg.name}/{name}/{cfg.seed}",
        tags={"rlformulate.candidate": name, "rlformulate.study": cfg.name, "rlformulate.key": key},
        parent_run_id=handle.parent_run_id,
    )
    try:
        entry = work(tracking.MLflowRecorder(uri, run_id))
        entry["mlflow_run_id"] = run_id
        tracking.end_run(uri, run_id, "FINISHED")
        return entry
    except BaseException as exc:
        message = f"{type(exc).__name__}: {exc}"
        interrupted = isinstance(exc, (KeyboardInterrupt, SystemExit))
        try:
            tracking.set_tags(uri, run_id, {"rlformulate.error": message[:5000]})
            tracking.end_run(uri, run_id, "KILLED" if interrupted else "FAILED")
        finally:
            if interrupted:
                raise
        raise CandidateFailed(name, message, run_id) from exc


def evaluate_candidate(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    handle: TrackingHandle,
    work_dir: Path,
    key: str = "",
) -> dict:
    """``score_candidate`` inside its own MLflow child run of the study's parent run."""
    policy_dir = work_dir / "policies" / (f"{name}-{key[:12]}" if key else name)
    return in_child_run(cfg, name, handle, key, lambda rec: score_candidate(cfg, name, dataset, policy_dir, rec))


def save_policy(algo, space: StateSpace, action_size: int, out_dir: Path) -> Path:
    """A self-describing policy: ``policy.d3`` plus the features it expects, in order."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(algo, RandomPolicy):
        (out_dir / "policy.json").write_text(json.dumps({"policy": "random", "action_size": action_size}))
        return out_dir
    algo.save(str(out_dir / "policy.d3"))
    meta = {
        "features": space.columns,
        "derived": [d.spec.model_dump() for d in space.derived],
        "action_size": action_size,
    }
    (out_dir / "policy.json").write_text(json.dumps(meta, indent=2))
    return out_dir


def failed_entry(name: str, error: str, run_id: str | None, space: StateSpace | None) -> dict:
    return {
        "name": name,
        "status": "failed",
        "reused": False,
        "mlflow_run_id": run_id,
        "features": space.columns if space else [],
        "ope": {},
        "ground_truth": None,
        "error": error,
    }
