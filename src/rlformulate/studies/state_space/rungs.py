"""One rung of one candidate in a search (``search.strategy`` successive_halving or hyperband), as plain functions.

``train_rung`` trains the candidate's CQL from its previous rung's checkpoint up to the rung's
steps, saves the new checkpoint, and scores it: below the last rung with the study's FQE (its
steps scaled to the rung, ``search.fqe_steps``), at the last rung with the full assessment
(``evaluate.assess_candidate``: FQE as configured, ground truth, state utilization), whose entry it
returns. ``rung_in_child_run`` does it inside the candidate's MLflow child run, which stays RUNNING
between rungs. The bookkeeping (who trains on, who is pruned) is Optuna's: ``search``.
"""

from __future__ import annotations

import time
from pathlib import Path

from rlformulate.data.table import LoggedDataset, to_mdp_dataset
from rlformulate.files import contained
from rlformulate.formulation.spaces import offline_observations, projection_indices
from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
from rlformulate.ope.clusters import resampled_units, row_clusters
from rlformulate.ope.fqe.fit import fit_fqe_ensemble
from rlformulate.ope.fqe.inputs import fqe_view
from rlformulate.policies.wrappers import ProjectedPolicy, RandomPolicy, save_policy
from rlformulate.runs.child_runs import TrackingHandle, in_child_run
from rlformulate.studies.state_space.config import StudyConfig
from rlformulate.studies.state_space.evaluate import (
    _bars,
    _candidate_params,
    assess_candidate,
    is_baseline,
)
from rlformulate.studies.state_space.plan import plan_study
from rlformulate.tracking import NullRecorder
from rlformulate.tracking.registry import load_checked_policy
from rlformulate.training.cql import continue_cql, fit_cql

RUNG_SCORE = "search.rung_score"
"""The child run's metric of its rung scores, one point per rung at the CQL steps trained so far."""


def rung_steps(cfg: StudyConfig) -> list[int]:
    """Cumulative CQL steps at the end of each rung."""
    return cfg.search.rungs(cfg.train.n_steps, cfg.train.n_steps_per_epoch)


def fqe_steps_at(cfg: StudyConfig, rung: int) -> int:
    """FQE steps of the score at ``rung``: ope.fqe.n_steps scaled by the rung's share of max_steps (whole epochs)."""
    steps, fqe = rung_steps(cfg), cfg.ope.fqe
    if rung == len(steps) - 1 or cfg.search.fqe_steps == "full":
        return fqe.n_steps
    scaled = fqe.n_steps * steps[rung] // steps[-1] // fqe.n_steps_per_epoch * fqe.n_steps_per_epoch
    return max(fqe.n_steps_per_epoch, scaled)


def checkpoint_dir(work_dir: Path, name: str, key: str, rung: int) -> Path:
    """Where the candidate's policy after ``rung`` is saved (each rung its own directory: a rerun finds the last)."""
    return contained(work_dir, "policies", f"{name}-{key[:12]}-rung-{rung}" if key else f"{name}-rung-{rung}")


def score_value(cfg: StudyConfig, estimate: dict) -> float:
    """What a rung compares: the selection rule's number of the FQE estimate (its value, or its lower bound)."""
    return float(estimate["ci_low"] if cfg.selection.rule == "lower_bound" else estimate["value"])


def train_rung(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    rung: int,
    work_dir: Path,
    key: str = "",
    previous_dir: str | None = None,  # the checkpoint of rung - 1 (None at rung 0)
    recorder=None,  # MLflowRecorder-like; NullRecorder when None
) -> dict:
    """Train the candidate up to rung ``rung``'s steps from ``previous_dir`` and score it.

    Returns ``{"rung", "steps", "score", "policy_dir", "cql_steps", "fqe_steps", "reused_checkpoint",
    "seconds"}`` and, at the last rung, ``"entry"``: the candidate's ``result.json`` entry. ``cql_steps``
    and ``fqe_steps`` are what the rung costs (FQE counted once per ensemble fit). A rung whose
    checkpoint a killed run had already saved is scored from it, not trained again
    (``reused_checkpoint``). Pure library work.
    """
    rec = recorder or NullRecorder()
    steps = rung_steps(cfg)
    last = rung == len(steps) - 1
    plan = plan_study(cfg, dataset)
    space = plan.spaces[name]
    started = time.perf_counter()
    base_cfg = cfg.train_for(name)
    delta = steps[rung] - (steps[rung - 1] if rung else 0)
    if rung == 0:
        rec.params({**_candidate_params(cfg, space, dataset, base_cfg), "search.rungs": ",".join(map(str, steps))})
    policy_dir = checkpoint_dir(work_dir, name, key, rung)
    reused = not is_baseline(cfg, name) and (policy_dir / "policy.json").is_file()
    if is_baseline(cfg, name):
        algo, delta = RandomPolicy(dataset.schema.action_size, cfg.seed), 0
    elif reused:  # trained and saved before a crash, not yet scored: a rerun scores it, training nothing again
        _, algo = load_checked_policy(policy_dir)
    else:
        train_cfg = base_cfg.model_copy(update={"n_steps": delta,
                                                "n_steps_per_epoch": min(base_cfg.n_steps_per_epoch, delta)})
        mdp = to_mdp_dataset(offline_observations(space, dataset.frame, cfg.seed), dataset,
                             plan.reward.relabel(dataset))
        label = f"{name} CQL rung {rung}"
        if previous_dir is None:
            algo = fit_cql(mdp, train_cfg, cfg.gamma, cfg.seed, logger_adapter=rec.adapter("cql"),
                           show_progress=_bars(cfg), label=label)
        else:
            import d3rlpy

            _, algo = load_checked_policy(previous_dir)
            algo.set_grad_step(steps[rung - 1])  # target copies keep their period across rungs
            d3rlpy.seed(cfg.seed + rung)  # this rung's batches: not a replay of the first rung's
            cql_log = rec.adapter("cql", epoch_offset=steps[rung - 1] // base_cfg.n_steps_per_epoch, params=False)
            algo = continue_cql(algo, mdp, train_cfg, logger_adapter=cql_log, show_progress=_bars(cfg), label=label)
    if not reused:  # written as one unit (save_policy): a policy.json there means the rung's training finished
        save_policy(algo, space, dataset.schema.action_size, policy_dir, dataset.schema.action_labels)
    trained = {"policy_dir": str(policy_dir), "train_seconds": round(time.perf_counter() - started, 2)}
    fqe_steps = fqe_steps_at(cfg, rung) * cfg.ope.fqe.ensemble
    out = {"rung": rung, "steps": steps[rung], "policy_dir": str(policy_dir), "cql_steps": delta,
           "fqe_steps": fqe_steps, "reused_checkpoint": reused}
    rec.artifact(str(policy_dir), artifact_path="policy")  # the latest checkpoint: where another machine continues
    if last:
        entry = assess_candidate(cfg, name, dataset, trained, rec)
        out.update(score=score_value(cfg, entry["ope"]["fqe"]), entry=entry)
    else:
        out["score"] = _rung_score(cfg, name, dataset, algo, fqe_steps_at(cfg, rung))
    rec.metrics({RUNG_SCORE: out["score"]}, step=steps[rung])
    out["seconds"] = round(time.perf_counter() - started, 2)
    return out


def _rung_score(cfg: StudyConfig, name: str, dataset: LoggedDataset, algo, n_steps: int) -> float:
    """The study's FQE (on the union space, as configured but with ``n_steps``) of the policy after a rung."""
    plan = plan_study(cfg, dataset)
    fqe_cfg = cfg.ope.fqe.model_copy(update={"n_steps": n_steps, "select": None})
    union_obs = offline_observations(plan.union, dataset.frame, cfg.seed)
    own = ProjectedPolicy(algo, projection_indices(plan.spaces[name], plan.union))
    policy, fqe_obs, init_obs = fqe_view(fqe_cfg, own, union_obs, dataset)
    boot = cfg.ope.bootstrap
    clusters = row_clusters(dataset, boot.cluster)
    _, _, fits = fit_fqe_ensemble(policy, fqe_obs, dataset, plan.reward.relabel(dataset), fqe_cfg, cfg.gamma,
                                  cfg.seed, init_obs, clusters, show_progress=_bars(cfg),
                                  label=f"{name} FQE")  # fits: V(s0) of each fit, (K, n0)
    units = resampled_units(fits, dataset, clusters)
    return score_value(cfg, bootstrap_ensemble_mean(units, boot.n_resamples, boot.confidence, seed=cfg.seed).to_dict())


def rung_in_child_run(
    cfg: StudyConfig,
    name: str,
    dataset: LoggedDataset,
    handle: TrackingHandle,
    rung: int,
    work_dir: Path,
    key: str = "",
    previous_dir: str | None = None,
    run_id: str | None = None,  # the child run earlier rungs wrote to; None at rung 0
) -> dict:
    """``train_rung`` in the candidate's child run (new at rung 0), left RUNNING until the search decides.

    Returns ``train_rung``'s record with ``mlflow_run_id``; raises CandidateFailed.
    """
    return in_child_run(cfg, name, handle, key,
                        lambda rec: train_rung(cfg, name, dataset, rung, work_dir, key, previous_dir, rec),
                        dataset, run_id=run_id, keep_open=True)
