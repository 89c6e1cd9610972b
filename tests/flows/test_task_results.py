"""Issue 31, item 4: every task says what it hands on (a frozen dataclass or frozen pydantic model, never a bare
dict), and what it hands on comes back unchanged from Prefect's persisted results and from another process."""

import dataclasses
import importlib
import json
import pickle
import pkgutil
import typing
import uuid

import pydantic
import pytest
from prefect import Task, flow, task
from prefect.serializers import PickleSerializer
from prefect.settings import PREFECT_LOCAL_STORAGE_PATH, temporary_settings

import rlformulate.tasks
from rlformulate.policies.references import PolicyHandle, random_handle
from rlformulate.runs.execution import FlowRun, StudySession
from rlformulate.tasks.results import (
    BehaviorProbabilities,
    CandidateEntry,
    DatasetFile,
    PolicyPair,
    RecordedResult,
    RungRecord,
    TrainedCandidate,
)


def all_tasks() -> dict[str, Task]:
    """Every ``@task`` defined in a module of ``rlformulate.tasks``, by its dotted name."""
    out = {}
    for info in pkgutil.iter_modules(rlformulate.tasks.__path__, "rlformulate.tasks."):
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if isinstance(value, Task) and value.fn.__module__ == module.__name__:
                out[f"{module.__name__}.{name}"] = value
    return out


def is_frozen_record(tp) -> bool:
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return tp.__dataclass_params__.frozen
    if isinstance(tp, type) and issubclass(tp, pydantic.BaseModel):
        return bool(tp.model_config.get("frozen"))
    return False


def test_the_record_check_tells_frozen_records_from_dicts():
    @dataclasses.dataclass
    class Mutable:
        x: int

    class Frozen(pydantic.BaseModel, frozen=True):
        x: int

    assert not any(is_frozen_record(t) for t in (dict, dict[str, str], str, Mutable, pydantic.BaseModel, None))
    assert is_frozen_record(Frozen) and is_frozen_record(StudySession) and is_frozen_record(DatasetFile)


def test_every_task_is_annotated_to_return_a_frozen_dataclass_not_a_dict():
    tasks = all_tasks()
    assert {"rlformulate.tasks.dataset.collect_dataset", "rlformulate.tasks.state_space.train_candidate",
            "rlformulate.tasks.online_eval.run_session"} <= set(tasks) and len(tasks) >= 17
    returns = {name: typing.get_type_hints(t.fn).get("return") for name, t in tasks.items()}
    assert {name: tp for name, tp in returns.items() if not is_frozen_record(tp)} == {}


HANDLE = PolicyHandle("study:outputs/s/S_orig", "study", "/flow/outputs/s/policies/S_orig/policy.d3", ("x", "y"), 4,
                      ({"name": "speed", "kind": "norm", "inputs": ["vx", "vy"]},), "sha256:ab12",
                      {"study": "outputs/s", "candidate": "S_orig"})
PAIR = {"good": {"handle": HANDLE.to_dict(), "ground_truth": {"return_mean": 1.5, "episodes": 3}},
        "bad": {"handle": random_handle("random", 4).to_dict(), "ground_truth": None}}
BEHAVIOR = {"source": "model", "path": "/flow/outputs/q/behavior/mu-1f.npy", "key": "1f", "column": None,
            "model": "logistic", "log_loss": 0.69, "mean_neg_log_prob": 0.7, "folds": 5, "features": ["x"],
            "calibration_ece": 0.01}
SESSION = StudySession("sqlite:///m.db", "1", "abc", {"S_orig": "k1", "S_less": "k2"}, True,
                       FlowRun("f-1", "brisk-otter", "nightly"))
EXAMPLES = [
    DatasetFile("/flow/outputs/datasets/lunarlander-0a/dataset.parquet"),
    SESSION,
    dataclasses.replace(SESSION, dataset={"fingerprint": "sha256:0a", "run_id": "r", "file": "dataset.parquet",
                                          "tracking_uri": "http://mlflow:5000"},
                        files={"/flow/mu.npy": {"sha256": "sha256:1f", "run_id": "r2", "file": "mu.npy",
                                                "tracking_uri": "http://mlflow:5000"}}),
    TrainedCandidate("/flow/outputs/s/policies/S_orig-0123", 12.5, "run-1"),
    PolicyPair.from_dict(PAIR),
    BehaviorProbabilities(BEHAVIOR),
    HANDLE,
    CandidateEntry({"name": "S_orig", "status": "finished", "reused": False, "mlflow_run_id": "run-1",
                    "ope": {"fqe": {"value": 1.0, "ci_low": 0.5, "ci_high": 1.5}}, "error": None}),
    RecordedResult({"study": "s", "candidates": [], "selected": None}, "/flow/outputs/s"),
    RungRecord({"rung": 1, "steps": 600, "score": 12.5, "policy_dir": "/flow/outputs/s/policies/S_orig-0123",
                "cql_steps": 400, "fqe_steps": 1000, "seconds": 3.5, "mlflow_run_id": "run-1"}),
]


def test_examples_cover_every_type_a_task_returns():
    returned = {typing.get_type_hints(t.fn)["return"] for t in all_tasks().values()}
    assert returned == {type(x) for x in EXAMPLES}


@pytest.mark.parametrize("value", EXAMPLES, ids=lambda x: type(x).__name__)
def test_a_task_result_round_trips_through_prefect_s_serializer_and_pickle(value):
    assert PickleSerializer().loads(PickleSerializer().dumps(value)) == value  # Prefect's persisted results
    assert pickle.loads(pickle.dumps(value)) == value  # worker processes and Dask workers


def test_dict_shaped_results_give_the_library_the_very_dict_it_made():
    """``result.json`` and the library get what they got before: the same keys, in the same order."""
    assert json.dumps(PolicyPair.from_dict(PAIR).to_dict()) == json.dumps(PAIR)
    trained = {"policy_dir": "/p", "train_seconds": 1.25, "mlflow_run_id": "r"}
    assert json.dumps(TrainedCandidate(**trained).to_dict()) == json.dumps(trained)
    assert SESSION.mlflow_info() == {"tracking_uri": "sqlite:///m.db", "experiment_id": "1", "parent_run_id": "abc"}
    assert SESSION.prefect_info() == {"flow_run_id": "f-1", "flow_run_name": "brisk-otter", "deployment": "nightly"}


def test_worker_copies_change_only_the_paths():
    pair = PolicyPair.from_dict(PAIR).with_paths(lambda path: f"/cache{path}")
    moved = pair.to_dict()
    assert moved["good"]["handle"]["path"] == "/cache" + HANDLE.path and moved["bad"]["handle"]["path"] is None
    assert {**moved["good"]["handle"], "path": HANDLE.path} == PAIR["good"]["handle"] and moved["bad"] == PAIR["bad"]
    behavior = BehaviorProbabilities(BEHAVIOR).at("/cache/mu.npy")
    assert behavior.path == "/cache/mu.npy" and {**behavior.info, "path": BEHAVIOR["path"]} == BEHAVIOR
    assert BEHAVIOR["path"] == "/flow/outputs/q/behavior/mu-1f.npy"  # the original is untouched


calls = []


@task(persist_result=True, cache_key_fn=lambda context, parameters: parameters["key"])
def _open(key: str) -> StudySession:
    calls.append(key)
    return SESSION


@flow
def _twice(key: str):
    first = _open(key, return_state=True)
    again = _open(key, return_state=True)
    return first, again


def test_a_persisted_session_is_reused_by_its_key_and_comes_back_equal(prefect_api, tmp_path):
    key = f"session-{uuid.uuid4().hex}"
    with temporary_settings(updates={PREFECT_LOCAL_STORAGE_PATH: tmp_path}):
        first, again = _twice(key)
        assert calls == [key] and again.name == "Cached"
        assert first.result() == again.result() == SESSION and isinstance(again.result(), StudySession)
