"""The MATB-II online study (the paper's section "Online Evaluation": RB vs RL vs RLFT).

Read top to bottom, it is the study: the logged data the RL agent was trained on, the RL agent
(the state-space study's champion), then one task per participant session (the simulated
participant with RB, RL or RLFT through the session's blocks), fan in, the long-format table of
the paper's metrics, its mean (sd) table and Mann-Whitney U tests, recorded. Finished sessions are
persisted by their key, so a rerun runs only what is missing or failed.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow, unmapped
from prefect.futures import wait

from rlformulate.data import sources
from rlformulate.files import contained
from rlformulate.flows.runtime import (
    for_workers,
    gather,
    retry_unless_diverged,
    run_study_flow,
)
from rlformulate.studies.online_eval import OnlineEvalConfig, plan_sessions
from rlformulate.tasks.dataset import collect_dataset
from rlformulate.tasks.online_eval import (
    open_online_study,
    record_online_study,
    resolve_agent,
    run_session,
)


@flow(name="online-eval-study", log_prints=True)
def online_eval_study(config: OnlineEvalConfig, output_dir: str, tracking_uri: str, artifact_root: str | None = None,
                      parent_run_id: str | None = None) -> dict:
    out = Path(output_dir)
    study_dir = contained(out, config.name)
    dataset_path = collect_dataset(config.dataset, str(out / "datasets"), config.runtime.bars()).path
    policy = resolve_agent(config, dataset_path, str(study_dir), tracking_uri)
    session = open_online_study(config, dataset_path, policy, tracking_uri, artifact_root, str(study_dir),
                                parent_run_id)
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    session = for_workers(config, dataset, session, artifact_root, [policy.path])  # on Dask: both by content

    sessions = plan_sessions(config)
    names = [s.name for s in sessions]
    run = run_session.with_options(
        retries=config.runtime.retries, retry_delay_seconds=config.runtime.retry_delay_seconds,
        retry_condition_fn=retry_unless_diverged,
    )
    futures = run.map(
        names, [session.keys[n] for n in names], sessions, unmapped(config),
        unmapped(dataset_path), unmapped(session), unmapped(policy), unmapped(str(study_dir)),
    )
    wait(futures)

    entries = gather(names, futures, session, config, "session")
    return record_online_study(config, entries, dataset_path, session, policy, str(study_dir)).result


def run_online_eval_study(config: OnlineEvalConfig, output_dir: Path, tracking_uri: str, artifact_root: str | None,
                          parent_run_id: str | None = None):
    """Run the flow with the configured task runner. Returns the flow's final state."""
    return run_study_flow(online_eval_study, config, output_dir, tracking_uri, artifact_root, parent_run_id)
