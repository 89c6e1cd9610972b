"""The state-space selection study (the paper's Lunar Lander table "State space selection via DM-FQE").

Read top to bottom, it is the paper's method: collect the logged data, fan out one task per
candidate (CQL on the candidate's space, FQE on the union, ground-truth rollouts), fan in,
select the argmax, record it.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow, unmapped
from prefect.futures import wait
from prefect.runtime import flow_run
from prefect.task_runners import ThreadPoolTaskRunner

from rlformulate import sources
from rlformulate.config.study import StudyConfig
from rlformulate.results import build_result, record_selection
from rlformulate.study import CandidateFailed, failed_entry, plan_study
from tasks.study import collect_dataset, evaluate_candidate, open_study


@flow(name="state-space-study", log_prints=True)
def state_space_study(config: StudyConfig, output_dir: str, tracking_uri: str, artifact_root: str | None = None) -> dict:
    out = Path(output_dir)
    study_dir = out / config.name
    dataset_path = collect_dataset(config.dataset, str(out / "datasets"), config.runtime.show_progress)
    mlflow_info = open_study(config, dataset_path, tracking_uri, artifact_root)

    names = [c.name for c in config.candidates]
    futures = evaluate_candidate.map(
        names, unmapped(config), unmapped(dataset_path), unmapped(mlflow_info), unmapped(str(study_dir))
    )
    wait(futures)

    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    plan = plan_study(config, dataset)
    entries = []
    for name, future in zip(names, futures):
        if future.state.is_completed():
            entries.append(future.result())
            continue
        exc = future.state.result(raise_on_failure=False)
        run_id = exc.mlflow_run_id if isinstance(exc, CandidateFailed) else None
        error = exc.error if isinstance(exc, CandidateFailed) else f"{type(exc).__name__}: {exc}"
        print(f"candidate {name} failed: {error}")
        entries.append(failed_entry(name, error, run_id, plan.spaces[name]))

    info = {k: mlflow_info[k] for k in ("tracking_uri", "experiment_id", "parent_run_id")}
    result = build_result(config, entries, dataset, info, str(flow_run.id), plan.union.columns)
    return record_selection(result, study_dir)


def run_state_space_study(config: StudyConfig, output_dir: Path, tracking_uri: str, artifact_root: str | None):
    """Run the flow with the configured parallelism. Returns the flow's final state."""
    runner = ThreadPoolTaskRunner(max_workers=config.runtime.max_workers)
    return state_space_study.with_options(task_runner=runner)(
        config=config, output_dir=str(output_dir), tracking_uri=tracking_uri,
        artifact_root=artifact_root, return_state=True,
    )
