"""The OPE-quality study (the paper's table "Off-Policy Evaluation performance on Lunar Lander", redone).

Read top to bottom: collect the logged data, get the behaviour policy's probabilities once, then
one task per policy (resolve or train it, FQE for it, every estimator with bootstrap intervals,
ground-truth rollouts), fan in, score each estimator against the discounted ground truth, record.
Finished policies are persisted by their key, so a rerun computes only what is missing or failed.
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
from rlformulate.studies.ope_quality import (
    OPEQualityStudyConfig,
    build_quality_result,
    plan_quality_study,
)
from rlformulate.tasks.dataset import collect_dataset
from rlformulate.tasks.ope_quality import (
    evaluate_policy,
    open_quality_study,
    prepare_behavior,
    record_quality,
)


@flow(name="ope-quality-study", log_prints=True)
def ope_quality_study(config: OPEQualityStudyConfig, output_dir: str, tracking_uri: str,
                      artifact_root: str | None = None, parent_run_id: str | None = None) -> dict:
    out = Path(output_dir)
    study_dir = contained(out, config.name)
    dataset_path = collect_dataset(config.dataset, str(out / "datasets"), config.runtime.bars()).path
    behavior = prepare_behavior(config, dataset_path, str(study_dir))
    session = open_quality_study(config, dataset_path, behavior, tracking_uri, artifact_root, str(study_dir),
                                 parent_run_id)
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    session = for_workers(config, dataset, session, artifact_root, [behavior.path])  # on Dask: both by content

    names = [p.name for p in config.policies]
    evaluate = evaluate_policy.with_options(
        retries=config.runtime.retries, retry_delay_seconds=config.runtime.retry_delay_seconds,
        retry_condition_fn=retry_unless_diverged,
    )
    futures = evaluate.map(
        names, [session.keys[n] for n in names], unmapped(config), unmapped(dataset_path),
        unmapped(session), unmapped(behavior), unmapped(str(study_dir)),
    )
    wait(futures)

    entries = gather(names, futures, session, config, "policy")

    space = plan_quality_study(config, dataset).space
    result = build_quality_result(config, entries, dataset, session.mlflow_info(), session.prefect_info(),
                                  space.columns, behavior.info)
    return record_quality(result, str(study_dir)).result


def run_ope_quality_study(config: OPEQualityStudyConfig, output_dir: Path, tracking_uri: str, artifact_root: str | None,
                          parent_run_id: str | None = None):
    """Run the flow with the configured task runner. Returns the flow's final state."""
    return run_study_flow(ope_quality_study, config, output_dir, tracking_uri, artifact_root, parent_run_id)
