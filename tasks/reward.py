"""Thin Prefect tasks of the reward study. They pass handles (paths, ids, configs, dicts), never torch objects."""

from __future__ import annotations

import logging
from pathlib import Path

from prefect import task
from prefect.cache_policies import NO_CACHE

from rlformulate.data import sources
from rlformulate.runs.execution import StudySession
from rlformulate.runs.remote_workers import open_worker_dataset, worker_dir, worker_file
from rlformulate.studies import reward
from rlformulate.studies.reward import RewardStudyConfig
from rlformulate.studies.reward.plan import open_reward_session
from rlformulate.tasks.context import current_flow_run, tracking_handle
from rlformulate.tasks.results import CandidateEntry, PolicyPair, RecordedResult
from rlformulate.tasks.worker import setup_worker
from rlformulate.training.epochs import quiet_d3rlpy_logs


@task(name="prepare-policies", cache_policy=NO_CACHE)
def prepare_policies(config: RewardStudyConfig, dataset_path: str, study_dir: str, tracking_uri: str) -> PolicyPair:
    """Resolve or train pi+ and pi- once (trained policies are reused from disk)."""
    logging.getLogger("rlformulate").setLevel(logging.INFO)
    quiet_d3rlpy_logs()
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    return PolicyPair.from_dict(reward.prepare_policies(config, dataset, Path(study_dir), tracking_uri))


@task(name="open-reward-study", cache_policy=NO_CACHE)
def open_reward_study(config: RewardStudyConfig, dataset_path: str, policies: PolicyPair, tracking_uri: str,
                      artifact_root: str | None, study_dir: str, parent_run_id: str | None = None) -> StudySession:
    """Start (or resume) the MLflow parent run."""
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    return open_reward_session(config, dataset, policies.to_dict(), tracking_uri, artifact_root, Path(study_dir),
                               current_flow_run(), parent_run_id)


def _reward_cache_key(context, parameters) -> str:
    """Persisted by the candidate's key: dataset, reward, state, policies' weights, OPE config, seed, version."""
    return f"reward-candidate-{parameters['name']}-{parameters['key']}"


@task(name="evaluate-reward", task_run_name="evaluate-{name}", cache_key_fn=_reward_cache_key, persist_result=True)
def evaluate_reward(name: str, key: str, config: RewardStudyConfig, dataset_path: str, session: StudySession,
                    policies: PolicyPair, work_dir: str) -> CandidateEntry:
    setup_worker(config)
    dataset = open_worker_dataset(config.dataset, dataset_path, session.dataset)
    # a worker without the flow's disk fetches pi+ and pi- by content
    policies = policies.with_paths(lambda path: worker_file(path, session.files.get(path)))
    return CandidateEntry(reward.evaluate_reward(config, name, dataset, policies.to_dict(), tracking_handle(session),
                                                 worker_dir(work_dir), key))


@task(name="record-reward-selection", cache_policy=NO_CACHE)
def record_reward_selection(result: dict, study_dir: str) -> RecordedResult:
    return RecordedResult(reward.record_reward_selection(result, Path(study_dir)), study_dir)
