"""Thin Prefect tasks of the OPE-quality study. They pass handles (paths, ids, configs, dicts), never torch objects."""

from __future__ import annotations

import logging
from pathlib import Path

from prefect import task
from prefect.cache_policies import NO_CACHE

from rlformulate.data import sources
from rlformulate.runs.execution import StudySession
from rlformulate.runs.remote_workers import open_worker_dataset, worker_dir, worker_file
from rlformulate.studies import ope_quality
from rlformulate.studies.ope_quality import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.plan import open_quality_session
from rlformulate.tasks.context import current_flow_run, tracking_handle
from rlformulate.tasks.results import BehaviorProbabilities, CandidateEntry, RecordedResult
from rlformulate.tasks.worker import setup_worker


@task(name="prepare-behavior", cache_policy=NO_CACHE)
def prepare_behavior(config: OPEQualityStudyConfig, dataset_path: str, study_dir: str) -> BehaviorProbabilities:
    """mu(a_t | s_t) of every logged row, once per study (logged, or a fitted model's; reused from disk)."""
    logging.getLogger("rlformulate").setLevel(logging.INFO)
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    return BehaviorProbabilities(ope_quality.prepare_behavior(config, dataset, Path(study_dir)))


@task(name="open-ope-quality-study", cache_policy=NO_CACHE)
def open_quality_study(config: OPEQualityStudyConfig, dataset_path: str, behavior: BehaviorProbabilities,
                       tracking_uri: str, artifact_root: str | None, study_dir: str,
                       parent_run_id: str | None = None) -> StudySession:
    """Start (or resume) the MLflow parent run."""
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    return open_quality_session(config, dataset, behavior.info, tracking_uri, artifact_root, Path(study_dir),
                                current_flow_run(), parent_run_id)


def _policy_cache_key(context, parameters) -> str:
    """Persisted by the policy's key: dataset, policy spec, state, reward, OPE, ground truth, behaviour, seed, version."""
    return f"ope-quality-{parameters['name']}-{parameters['key']}"


@task(name="evaluate-policy", task_run_name="evaluate-{name}", cache_key_fn=_policy_cache_key, persist_result=True)
def evaluate_policy(name: str, key: str, config: OPEQualityStudyConfig, dataset_path: str, session: StudySession,
                    behavior: BehaviorProbabilities, study_dir: str) -> CandidateEntry:
    setup_worker(config)
    dataset = open_worker_dataset(config.dataset, dataset_path, session.dataset)
    if behavior.path:  # a worker without the flow's disk fetches it by content
        behavior = behavior.at(worker_file(behavior.path, session.files.get(behavior.path)))
    return CandidateEntry(ope_quality.evaluate_policy(config, name, dataset, behavior.info, tracking_handle(session),
                                                      worker_dir(study_dir), key))


@task(name="record-ope-quality", cache_policy=NO_CACHE)
def record_quality(result: dict, study_dir: str) -> RecordedResult:
    return RecordedResult(ope_quality.record_quality(result, Path(study_dir)), study_dir)
