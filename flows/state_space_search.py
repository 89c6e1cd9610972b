"""The rungs of a state-space search (``search.strategy`` successive_halving or hyperband), fanned out by Prefect.

Each rung: the candidates still alive train on from their last checkpoint and are scored, one
``train-rung`` task each on the study's task runner (process pool, threads or Dask); each result is
reported to Optuna as it arrives; then the pruner decides who trains on
(``rlformulate.studies.state_space.search``). A rung a killed execution had finished is in Optuna's
storage, so a rerun starts where it stopped.
"""

from __future__ import annotations

from prefect.futures import as_completed

from rlformulate.flows.runtime import retry_unless_diverged
from rlformulate.runs.child_runs import CandidateFailed, failed_entry
from rlformulate.runs.execution import attach_reused, end_stale_children
from rlformulate.studies.state_space.evaluate import is_baseline
from rlformulate.studies.state_space.search import (
    SearchBook,
    close_decided,
    log_budget,
)
from rlformulate.tasks.state_space import train_rung


def search_candidates(config, dataset_path: str, session, study_dir: str, plan) -> tuple[list[dict], dict]:
    """Run the search's rungs; returns (the candidates' entries in config order, result.json's ``search``)."""
    book = SearchBook(config, study_dir, session.keys)
    print(f"search ({config.search.strategy}): {len(book.names)} candidates, rungs at {book.steps} CQL steps; "
          f"Optuna study {book.study.study_name} in {book.summary()['storage']}")
    options = dict(retries=config.runtime.retries, retry_delay_seconds=config.runtime.retry_delay_seconds,
                   retry_condition_fn=retry_unless_diverged)
    task = train_rung.with_options(**options)
    failed: dict[str, dict] = {}
    for rung in range(len(book.steps)):
        todo = [n for n in book.alive(rung) if n not in failed and not book.reported(n, rung)]
        futures = {}
        for name in todo:
            previous = None if rung == 0 or is_baseline(config, name) else \
                {"policy_dir": book.last_checkpoint(name, rung), "mlflow_run_id": book.run_id(name)}
            futures[task.submit(name, session.keys[name], rung, config, dataset_path, session, study_dir, previous,
                                book.run_id(name))] = name
        for future in as_completed(list(futures)):
            future.wait()  # its final state from the task itself
            name = futures[future]
            if future.state.is_completed():
                book.record(name, future.result().record)  # in Optuna's storage as soon as it is done
                continue
            exc = future.state.result(raise_on_failure=False)
            error = exc.error if isinstance(exc, CandidateFailed) else f"{type(exc).__name__}: {exc}"
            run_id = exc.mlflow_run_id if isinstance(exc, CandidateFailed) else book.run_id(name)
            print(f"candidate {name} failed at rung {rung}: {error}")
            failed[name] = failed_entry(name, error, run_id, plan.spaces[name])
        decisions = book.decide(rung)
        close_decided(book, decisions, session.tracking_uri)
        if rung + 1 < len(book.steps):
            print(f"rung {rung} ({book.steps[rung]} steps): {len(todo)} trained, {len(book.alive(rung + 1))} go on")
        else:
            print(f"rung {rung} ({book.steps[rung]} steps, the last): {len(todo)} trained and assessed")
    end_stale_children(session)  # runs a killed execution left RUNNING (a rung it never finished)
    # result.json's candidates are those the search finished (or that failed): a pruned one has no estimate of
    # its own, and the search section records its rungs and where it stopped (the result's shared contract
    # knows only finished and failed candidates)
    entries = [e for name in book.names if (e := _entry(book, name, failed, session, config, plan)) is not None]
    log_budget(book, session.tracking_uri, session.parent_run_id)
    return entries, book.summary()


def _entry(book: SearchBook, name: str, failed: dict, session, config, plan) -> dict | None:
    if name in failed:
        return failed[name]
    if book.state(name) == "PRUNED":
        return None
    entry = book.entry(name)
    if entry is None:  # neither pruned nor through the last rung: a rung before failed in an earlier execution
        return failed_entry(name, "the search did not finish this candidate; rerun continues it",
                            book.run_id(name), plan.spaces[name])
    entry = {**entry, "search": {"rungs": book.rungs_of(name)}}
    run_id = entry.get("mlflow_run_id")
    if not _under(session, run_id):
        entry = attach_reused(entry, session, config)  # finished under an earlier parent run
    return entry


def _under(session, run_id: str | None) -> bool:
    from rlformulate.runs.child_runs import run_info_or_none

    info = run_info_or_none(session.tracking_uri, run_id)
    return info is not None and info["tags"].get("mlflow.parentRunId") == session.parent_run_id
