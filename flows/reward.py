"""The reward-selection study (the paper's table "Reward function selection via DM-FQE").

Read top to bottom, it is the paper's method: collect the logged data, get a good and a bad
policy, then one task per candidate reward (relabel, FQE for both policies, separation of their
standardized value distributions), fan in, select the most separating reward, record it.
Finished candidates are persisted by their key, so a rerun computes only what is missing or failed.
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
from rlformulate.studies.reward import (
    RewardStudyConfig,
    build_reward_result,
    plan_reward_study,
)
from rlformulate.tasks.dataset import collect_dataset
from rlformulate.tasks.reward import (
    evaluate_reward,
    open_reward_study,
    prepare_policies,
    record_reward_selection,
)


@flow(name="reward-study", log_prints=True)
def reward_study(config: RewardStudyConfig, output_dir: str, tracking_uri: str, artifact_root: str | None = None,
                 parent_run_id: str | None = None) -> dict:
    out = Path(output_dir)
    study_dir = contained(out, config.name)
    dataset_path = collect_dataset(config.dataset, str(out / "datasets"), config.runtime.bars()).path
    policies = prepare_policies(config, dataset_path, str(study_dir), tracking_uri)
    session = open_reward_study(config, dataset_path, policies, tracking_uri, artifact_root, str(study_dir),
                                parent_run_id)
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    # on Dask: the dataset, pi+ and pi- by content
    session = for_workers(config, dataset, session, artifact_root, policies.paths())

    names = [r.name for r in config.rewards]
    evaluate = evaluate_reward.with_options(
        retries=config.runtime.retries, retry_delay_seconds=config.runtime.retry_delay_seconds,
        retry_condition_fn=retry_unless_diverged,
    )
    futures = evaluate.map(
        names, [session.keys[n] for n in names], unmapped(config), unmapped(dataset_path),
        unmapped(session), unmapped(policies), unmapped(str(study_dir)),
    )
    wait(futures)

    plan = plan_reward_study(config, dataset)
    entries = gather(names, futures, session, config, "reward candidate", space_of=lambda name: plan.space)

    result = build_reward_result(config, entries, dataset, session.mlflow_info(), session.prefect_info(),
                                 plan.space.columns, policies.to_dict())
    return record_reward_selection(result, str(study_dir)).result


def run_reward_study(config: RewardStudyConfig, output_dir: Path, tracking_uri: str, artifact_root: str | None,
                     parent_run_id: str | None = None):
    """Run the flow with the configured task runner. Returns the flow's final state."""
    return run_study_flow(reward_study, config, output_dir, tracking_uri, artifact_root, parent_run_id)
