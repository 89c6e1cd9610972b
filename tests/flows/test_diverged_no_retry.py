"""Issue 18, item 6: a diverged candidate is not retried (it would diverge again); other failures are."""

import pytest
from mlflow import MlflowClient
from prefect.states import Failed

from rlformulate.flows.runtime import retry_unless_diverged
from rlformulate.flows.state_space import run_state_space_study
from rlformulate.runs.child_runs import CandidateFailed
from rlformulate.training.epochs import TrainingDiverged
from tests.flows.test_failures import DIVERGE
from tests.flows.tiny import tiny_config


def _failed(exc):
    return Failed(data=exc, message=repr(exc))


def test_the_retry_condition_tells_divergence_from_other_failures():
    diverged = CandidateFailed("S_more", "TrainingDiverged: CQL loss is nan at epoch 1", "run")
    try:
        try:
            raise TrainingDiverged("CQL loss is nan")
        except TrainingDiverged as inner:
            raise CandidateFailed("S_more", "TrainingDiverged: CQL loss is nan", "run") from inner
    except CandidateFailed as chained:
        assert retry_unless_diverged(None, None, _failed(chained)) is False
    assert retry_unless_diverged(None, None, _failed(diverged)) is False  # its cause lost in a pickle
    assert retry_unless_diverged(None, None, _failed(TrainingDiverged("nan"))) is False
    assert retry_unless_diverged(None, None, _failed(CandidateFailed("S", "ConnectionError: lost", "r"))) is True
    assert retry_unless_diverged(None, None, _failed(ConnectionError("lost"))) is True


@pytest.mark.slow
def test_a_diverged_candidate_runs_once_despite_retries(tmp_path, monkeypatch, prefect_api):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "outputs"
    out.mkdir()
    uri = f"sqlite:///{out / 'mlflow.db'}"
    cfg = tiny_config("name=div-retry", DIVERGE, "runtime.task_runner=thread", "runtime.retries=2",
                      "runtime.retry_delay_seconds=[0]")
    result = run_state_space_study(cfg, out, uri, (out / "mlartifacts").as_uri()).result()
    by = {c["name"]: c for c in result["candidates"]}
    assert by["S_more"]["status"] == "failed" and "diverged" in by["S_more"]["error"]
    runs = MlflowClient(uri).search_runs([result["mlflow"]["experiment_id"]],
                                         f"tags.mlflow.parentRunId = '{result['mlflow']['parent_run_id']}'")
    attempts = [r.info.status for r in runs if r.data.tags["rlformulate.candidate"] == "S_more"]
    assert attempts == ["FAILED"]  # one attempt, not 1 + 2 retries
