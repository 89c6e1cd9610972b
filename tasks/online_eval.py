"""Thin Prefect tasks of the online study. They pass handles (paths, ids, configs, dicts), never torch objects."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from prefect import task
from prefect.cache_policies import NO_CACHE

from rlformulate.data import sources
from rlformulate.policies.references import PolicyHandle
from rlformulate.runs.execution import StudySession
from rlformulate.runs.remote_workers import open_worker_dataset, worker_dir, worker_file
from rlformulate.studies import online_eval
from rlformulate.studies.online_eval import OnlineEvalConfig, ParticipantSession
from rlformulate.studies.online_eval.plan import (
    open_online_eval_session,
    resolve_rl_agent,
)
from rlformulate.tasks.context import current_flow_run, tracking_handle
from rlformulate.tasks.results import CandidateEntry, RecordedResult
from rlformulate.tasks.worker import setup_worker


@task(name="resolve-rl-agent", cache_policy=NO_CACHE)
def resolve_agent(config: OnlineEvalConfig, dataset_path: str, study_dir: str, tracking_uri: str) -> PolicyHandle:
    """The RL agent's policy (``agents.rl``), resolved once: a ConfigError (exit 2) names a bad reference."""
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    return PolicyHandle.from_dict(resolve_rl_agent(config, dataset, tracking_uri, Path(study_dir)))


@task(name="open-online-study", cache_policy=NO_CACHE)
def open_online_study(config: OnlineEvalConfig, dataset_path: str, policy: PolicyHandle, tracking_uri: str,
                      artifact_root: str | None, study_dir: str, parent_run_id: str | None = None) -> StudySession:
    """Start (or resume) the MLflow parent run."""
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    return open_online_eval_session(config, dataset, policy.to_dict(), tracking_uri, artifact_root, Path(study_dir),
                                    current_flow_run(), parent_run_id)


def _session_cache_key(context, parameters) -> str:
    """Persisted by the session's key: participant, agent, order, scenario, schedule, policy, fine-tuning, version."""
    return f"online-session-{parameters['name']}-{parameters['key']}"


@task(name="run-session", task_run_name="session-{name}", cache_key_fn=_session_cache_key, persist_result=True)
def run_session(name: str, key: str, participant_session: ParticipantSession, config: OnlineEvalConfig,
                dataset_path: str, session: StudySession, policy: PolicyHandle, work_dir: str) -> CandidateEntry:
    setup_worker(config)
    dataset = open_worker_dataset(config.dataset, dataset_path, session.dataset)
    if policy.path:  # a worker without the flow's disk fetches the RL policy by content
        policy = replace(policy, path=worker_file(policy.path, session.files.get(policy.path)))
    return CandidateEntry(online_eval.evaluate_session(config, participant_session, dataset, policy.to_dict(),
                                                       tracking_handle(session), worker_dir(work_dir), key))


@task(name="record-online-study", cache_policy=NO_CACHE)
def record_online_study(config: OnlineEvalConfig, entries: list[dict], dataset_path: str, session: StudySession,
                        policy: PolicyHandle, study_dir: str) -> RecordedResult:
    """The long-format table and its analysis, recorded on the parent run; ``result.json``."""
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    result = online_eval.build_online_result(config, entries, dataset, session.mlflow_info(), session.prefect_info(),
                                             policy.to_dict(), Path(study_dir))
    return RecordedResult(online_eval.record_online_result(result, Path(study_dir)), study_dir)
