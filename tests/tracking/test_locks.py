"""Issue 18, item 4 (library side): a locked SQLite store is retried, and a resume never hides an error.

The locks here are real: a second SQLite connection holds an exclusive transaction on the file.
"""

import json
import sqlite3
import threading
import time

import pytest
from mlflow.exceptions import MlflowException

from rlformulate import tracking
from rlformulate.runs.execution import resumable_parent
from rlformulate.tracking.runs import is_locked


def _hold_lock(path, seconds):
    """An exclusive transaction on ``path`` for ``seconds``, in a thread; returns once it holds (fails the test if
    the lock was not taken within 5 s)."""
    held = threading.Event()
    failed = []

    def hold():
        try:
            con = sqlite3.connect(path, timeout=0, isolation_level=None)
            con.execute("BEGIN EXCLUSIVE")
            assert con.in_transaction
        except Exception as exc:  # reported by the test thread below, not lost in this one
            failed.append(exc)
            held.set()
            return
        held.set()
        time.sleep(seconds)
        con.execute("COMMIT")
        con.close()
    thread = threading.Thread(target=hold)
    thread.start()
    assert held.wait(5), "the exclusive lock was not taken within 5 s"
    assert not failed, f"the exclusive lock was not taken: {failed[0]!r}"
    return thread


def _writer(path, attempts):
    def write():
        attempts.append(time.monotonic())
        con = sqlite3.connect(path, timeout=0)  # no busy wait: "database is locked" at once, as in a deadlock
        try:
            with con:
                con.execute("INSERT INTO metrics VALUES (1.0)")
        finally:
            con.close()
    return write


def test_a_locked_write_is_retried_with_backoff_until_it_succeeds(tmp_path):
    path = tmp_path / "store.db"
    with sqlite3.connect(path) as con:
        con.execute("CREATE TABLE metrics (value REAL)")
    attempts = []
    thread = _hold_lock(path, 0.8)
    with pytest.raises(sqlite3.OperationalError, match="database is locked"):
        _writer(path, [])()  # the lock is real
    tracking.retry_locked(_writer(path, attempts), base_delay=0.05)
    thread.join()
    assert len(attempts) >= 3
    gaps = [b - a for a, b in zip(attempts, attempts[1:])]
    assert gaps[-1] > gaps[0]  # backing off
    with sqlite3.connect(path) as con:
        assert con.execute("SELECT COUNT(*) FROM metrics").fetchone() == (1,)  # written once


def test_only_locked_errors_are_retried(tmp_path):
    calls = []

    def broken():
        calls.append(1)
        raise MlflowException("RESOURCE_DOES_NOT_EXIST: Run with id=x not found")
    with pytest.raises(MlflowException):
        tracking.retry_locked(broken, base_delay=0.01)
    assert calls == [1]
    path = tmp_path / "s.db"
    sqlite3.connect(path).execute("CREATE TABLE metrics (value REAL)").connection.close()
    thread = _hold_lock(path, 0.5)
    with pytest.raises(sqlite3.OperationalError, match="database is locked") as low:
        _writer(path, [])()  # the lock is held: this write must fail
    thread.join()
    wrapped = MlflowException("(sqlite3.OperationalError) see cause")  # as MLflow's SQL store wraps it
    wrapped.__cause__ = low.value
    assert is_locked(wrapped)
    assert is_locked(low.value)
    other = MlflowException("(sqlite3.OperationalError) see cause")
    other.__cause__ = sqlite3.OperationalError("no such table: metrics")  # the same wrapping, not a lock
    assert not is_locked(other)
    assert not is_locked(MlflowException("RESOURCE_DOES_NOT_EXIST: Run with id=x not found"))
    _writer(path, [])()  # released: the same write now succeeds
    with sqlite3.connect(path) as con:
        assert con.execute("SELECT COUNT(*) FROM metrics").fetchone() == (1,)


def test_a_missing_parent_run_starts_afresh_but_a_broken_store_is_not_hidden(tmp_path):
    out = tmp_path / "outputs"
    uri = f"sqlite:///{out / 'mlflow.db'}"
    exp = tracking.get_or_create_experiment(uri, "s")
    study = out / "s"
    study.mkdir()
    (study / "run.json").write_text(json.dumps({"status": "running", "tracking_uri": uri, "parent_run_id": "0" * 32}))
    assert resumable_parent(study, uri) is None  # not found: a new parent run
    parent = tracking.start_run(uri, exp, run_name="s/run", tags={})
    (study / "run.json").write_text(json.dumps({"status": "running", "tracking_uri": uri, "parent_run_id": parent}))
    assert resumable_parent(study, uri) == parent

    broken = tmp_path / "broken.db"
    broken.write_bytes(b"not a database" * 100)
    buri = f"sqlite:///{broken}"
    (study / "run.json").write_text(json.dumps({"status": "running", "tracking_uri": buri, "parent_run_id": parent}))
    with pytest.raises(Exception) as err:  # noqa: PT011 - whatever MLflow raises, it must reach the user
        resumable_parent(study, buri)
    assert "not found" not in str(err.value).lower()


def test_the_fluent_model_log_of_a_registration_is_retried_while_the_store_is_locked(tmp_path, monkeypatch):
    """``mlflow.models.Model.log`` is not a call of the retrying client: register_policy retries it itself."""
    import d3rlpy
    import mlflow.models
    from sqlalchemy.exc import OperationalError

    from rlformulate.formulation.spaces import StateSpace
    from rlformulate.policies.wrappers import save_policy

    algo = d3rlpy.algos.DiscreteCQLConfig(encoder_factory=d3rlpy.models.VectorEncoderFactory([8])).create(device="cpu:0")
    algo.create_impl((2,), 2)
    policy_dir = save_policy(algo, StateSpace(name="S", base=("a", "b")), 2, tmp_path / "S")
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    exp = tracking.get_or_create_experiment(uri, "p", artifact_location=(tmp_path / "mlartifacts").as_uri())
    run = tracking.start_run(uri, exp, "p/S/0", {})
    real, calls = mlflow.models.Model.log, []

    def locked_once(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise OperationalError("INSERT INTO logged_model_params", {}, Exception("database is locked"))
        return real(*args, **kwargs)

    monkeypatch.setattr(mlflow.models.Model, "log", locked_once)
    assert tracking.register_policy(uri, run, policy_dir, "p-policy") == "1"
    assert len(calls) == 2
