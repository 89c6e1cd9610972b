"""Thin Prefect tasks of the state-space study. They pass handles (paths, ids, configs), never torch objects."""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.cache_policies import NO_CACHE

from rlformulate.data import sources
from rlformulate.runs.execution import StudySession
from rlformulate.runs.remote_workers import (
    localize_policy,
    open_worker_dataset,
    worker_dir,
)
from rlformulate.studies import state_space
from rlformulate.studies.state_space import StudyConfig
from rlformulate.studies.state_space.plan import open_state_space_session
from rlformulate.tasks.context import current_flow_run, tracking_handle
from rlformulate.tasks.results import CandidateEntry, RecordedResult, RungRecord, TrainedCandidate
from rlformulate.tasks.worker import setup_worker


@task(name="open-study", cache_policy=NO_CACHE)
def open_study(config: StudyConfig, dataset_path: str, tracking_uri: str, artifact_root: str | None,
               study_dir: str, parent_run_id: str | None = None) -> StudySession:
    """Check the plan against the dataset, then start (or resume) the MLflow parent run."""
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    return open_state_space_session(config, dataset, tracking_uri, artifact_root, Path(study_dir),
                                    current_flow_run(), parent_run_id)


def _train_cache_key(context, parameters) -> str:
    """Persisted by the candidate's training key (dataset fingerprint, spec, train config, seed, version): a rerun
    with other OPE settings reuses the policy."""
    return f"train-{parameters['name']}-{parameters['train_key']}"


def _candidate_cache_key(context, parameters) -> str:
    """Persisted by the candidate's key: dataset fingerprint, spec, train/OPE config, seed, version."""
    return f"candidate-{parameters['name']}-{parameters['key']}"


@task(name="train-candidate", task_run_name="train-{name}", cache_key_fn=_train_cache_key, persist_result=True)
def train_candidate(name: str, key: str, train_key: str, config: StudyConfig, dataset_path: str,
                    session: StudySession, work_dir: str) -> TrainedCandidate:
    """CQL on the candidate's space, in its MLflow child run; returns where the policy is."""
    setup_worker(config)
    dataset = open_worker_dataset(config.dataset, dataset_path, session.dataset)
    return TrainedCandidate(**state_space.train_in_child_run(config, name, dataset, tracking_handle(session),
                                                             worker_dir(work_dir), key, train_key))


@task(name="assess-candidate", task_run_name="assess-{name}", cache_key_fn=_candidate_cache_key,
      persist_result=True)
def assess_candidate(name: str, key: str, trained: TrainedCandidate, config: StudyConfig, dataset_path: str,
                     session: StudySession, work_dir: str) -> CandidateEntry:
    """FQE on the union space and the ground truth of the trained policy; returns the candidate's entry."""
    setup_worker(config)
    dataset = open_worker_dataset(config.dataset, dataset_path, session.dataset)
    policy = trained.to_dict()
    if not state_space.is_baseline(config, name):  # a worker that does not see the training's disk fetches it
        policy = localize_policy({**policy, "status": "finished"}, worker_dir(work_dir), session.tracking_uri)
    return CandidateEntry(state_space.assess_in_child_run(config, name, dataset, tracking_handle(session), policy,
                                                          key))


@task(name="train-rung", task_run_name="rung-{rung}-{name}", cache_policy=NO_CACHE)
def train_rung(name: str, key: str, rung: int, config: StudyConfig, dataset_path: str, session: StudySession,
               work_dir: str, previous: dict | None = None, run_id: str | None = None) -> RungRecord:
    """One rung of a search: CQL from the candidate's last checkpoint up to the rung's steps, then its score.

    Not cached by Prefect: the search's Optuna storage records every finished rung (``state_space.search``).
    ``previous`` is the last rung's checkpoint as an entry (``policy_dir``, ``mlflow_run_id``): a worker that
    does not see the flow's disk fetches it from the child run.
    """
    from rlformulate.studies.state_space.rungs import rung_in_child_run

    setup_worker(config)
    dataset = open_worker_dataset(config.dataset, dataset_path, session.dataset)
    previous_dir = None
    if previous is not None:
        previous_dir = localize_policy({**previous, "status": "finished"}, worker_dir(work_dir),
                                       session.tracking_uri)["policy_dir"]
    return RungRecord(rung_in_child_run(config, name, dataset, tracking_handle(session), rung, worker_dir(work_dir),
                                        key, previous_dir, run_id))


@task(name="record-selection", cache_policy=NO_CACHE)
def record_selection(result: dict, study_dir: str) -> RecordedResult:
    return RecordedResult(state_space.record_selection(result, Path(study_dir)), study_dir)
