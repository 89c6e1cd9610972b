"""The state-space selection study (the paper's Lunar Lander table "State space selection via DM-FQE").

Read top to bottom, it is the paper's method: collect the logged data, fan out two tasks per
candidate (CQL on the candidate's space; then FQE on the union and ground-truth rollouts), fan in,
select the argmax, record it. Finished candidates are persisted by their key, so a rerun
reuses them and computes only what is missing or failed; trained policies by their training key,
so a rerun with other OPE settings scores them again without training them again.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow, unmapped
from prefect.futures import as_completed, wait

from rlformulate.data import sources
from rlformulate.files import contained
from rlformulate.flows.runtime import (
    for_workers,
    gather,
    retry_unless_diverged,
    run_study_flow,
)
from rlformulate.flows.state_space_search import search_candidates
from rlformulate.studies.state_space import StudyConfig, build_result, plan_study, training_key
from rlformulate.tasks.dataset import collect_dataset
from rlformulate.tasks.state_space import (
    assess_candidate,
    open_study,
    record_selection,
    train_candidate,
)


@flow(name="state-space-study", log_prints=True)
def state_space_study(config: StudyConfig, output_dir: str, tracking_uri: str, artifact_root: str | None = None,
                      parent_run_id: str | None = None) -> dict:
    out = Path(output_dir)
    study_dir = contained(out, config.name)
    dataset_path = collect_dataset(config.dataset, str(out / "datasets"), config.runtime.bars()).path
    session = open_study(config, dataset_path, tracking_uri, artifact_root, str(study_dir), parent_run_id)
    dataset = sources.open_dataset(config.dataset, Path(dataset_path))
    session = for_workers(config, dataset, session, artifact_root)  # on Dask: the dataset by content

    plan = plan_study(config, dataset)
    if config.search.adaptive:  # rungs of successive halving, Optuna's pruner deciding who trains on
        entries, search = search_candidates(config, dataset_path, session, str(study_dir), plan)
        result = build_result(config, entries, dataset, session.mlflow_info(), session.prefect_info(),
                              plan.union.columns)
        return record_selection({**result, "search": search}, str(study_dir)).result

    names = [c.name for c in config.candidates]
    keys = [session.keys[n] for n in names]
    train_keys = [training_key(config, n, dataset.fingerprint, session.tracking_uri) for n in names]
    options = dict(retries=config.runtime.retries, retry_delay_seconds=config.runtime.retry_delay_seconds,
                   retry_condition_fn=retry_unless_diverged)
    args = (unmapped(config), unmapped(dataset_path), unmapped(session), unmapped(str(study_dir)))
    trained = train_candidate.with_options(**options).map(names, keys, train_keys, *args)
    # Each candidate's FQE and rollouts start as soon as its own CQL fit is done: a worker that
    # finishes a fit takes the next task (another fit, or an assessment), none waits for the slowest.
    assess = assess_candidate.with_options(**options)
    futures = dict(zip(names, trained))  # a failed training stays its candidate's last future
    for done in as_completed(trained):
        done.wait()  # its final state from the task itself (the API may not have recorded it yet)
        if done.state.is_completed():
            i = trained.index(done)
            futures[names[i]] = assess.submit(names[i], keys[i], done, config, dataset_path, session, str(study_dir))
    wait(list(futures.values()))

    entries = gather(names, [futures[n] for n in names], session, config, "candidate",
                     space_of=lambda name: plan.spaces[name], study_dir=str(study_dir))

    result = build_result(config, entries, dataset, session.mlflow_info(), session.prefect_info(), plan.union.columns)
    return record_selection(result, str(study_dir)).result


def run_state_space_study(config: StudyConfig, output_dir: Path, tracking_uri: str, artifact_root: str | None,
                          parent_run_id: str | None = None):
    """Run the flow with the configured task runner. Returns the flow's final state."""
    return run_study_flow(state_space_study, config, output_dir, tracking_uri, artifact_root, parent_run_id)
