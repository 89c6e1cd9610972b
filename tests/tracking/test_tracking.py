"""rlformulate.tracking against a real MLflow SQLite store and a real tiny d3rlpy fit."""

import hashlib
import json
import os
from pathlib import Path

import d3rlpy
import mlflow
import numpy as np
import pandas as pd
import pytest

from rlformulate import tracking

FEATURES = ["a", "b", "c"]


@pytest.fixture
def store(tmp_path, monkeypatch):
    """(tracking_uri, experiment_id) of a fresh SQLite store in tmp_path.

    The cwd is tmp_path/cwd, so anything that falls back to MLflow's default
    ./mlflow.db or d3rlpy's ./d3rlpy_logs shows up there.
    """
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    exp_id = tracking.get_or_create_experiment(
        uri, "study", artifact_location=(tmp_path / "mlartifacts").as_uri()
    )
    return uri, exp_id


def _tiny_dataset(seed: int = 0) -> tuple[d3rlpy.dataset.MDPDataset, np.ndarray]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(200, 3)).astype(np.float32)
    terminals = np.zeros(200, dtype=np.float32)
    terminals[19::20] = 1.0
    dataset = d3rlpy.dataset.MDPDataset(
        observations=obs,
        actions=rng.integers(0, 2, size=200),
        rewards=rng.normal(size=200).astype(np.float32),
        terminals=terminals,
        action_size=2,
    )
    return dataset, obs


def _fit_tiny(logger_adapter) -> tuple[d3rlpy.algos.DiscreteCQL, list, np.ndarray]:
    dataset, obs = _tiny_dataset()
    algo = d3rlpy.algos.DiscreteCQLConfig(batch_size=8).create(device="cpu:0")
    results = algo.fit(
        dataset,
        n_steps=20,
        n_steps_per_epoch=10,
        logger_adapter=logger_adapter,
        show_progress=False,
    )
    return algo, results, obs


def test_get_or_create_experiment_is_idempotent(store, tmp_path):
    uri, exp_id = store
    assert tracking.get_or_create_experiment(uri, "study") == exp_id
    experiment = mlflow.MlflowClient(uri).get_experiment(exp_id)
    assert experiment.artifact_location == (tmp_path / "mlartifacts").as_uri()


def test_adapter_logs_epochs_and_params_to_the_run(store, tmp_path):
    uri, exp_id = store
    run_id = tracking.start_run(uri, exp_id, "study/S_orig/0", {"rlformulate.candidate": "S_orig"})

    factory = tracking.MLflowAdapterFactory(uri, run_id, "cql")
    _, results, _ = _fit_tiny(factory)

    client = mlflow.MlflowClient(uri)
    history = client.get_metric_history(run_id, "cql.loss")
    # d3rlpy numbers epochs from 1; one point per epoch, at step=epoch.
    assert sorted(m.step for m in history) == [1, 2]
    by_step = {m.step: m.value for m in history}
    for epoch, metrics in results:
        assert by_step[epoch] == pytest.approx(metrics["loss"])

    run = client.get_run(run_id)
    assert {"cql.loss", "cql.td_loss", "cql.conservative_loss"} <= set(run.data.metrics)
    params = run.data.params
    assert params["cql.action_size"] == "2"
    assert params["cql.observation_shape"] == "[3]"
    assert params["cql.config"] == "discrete_cql"
    assert params["cql.config.batch_size"] == "8"
    assert params["cql.config.optim_factory"] == "adam"
    assert params["cql.config.optim_factory.betas"] == "[0.9, 0.999]"
    assert all(k.startswith("cql.") for k in params)
    assert run.info.status == "RUNNING"  # the adapter never ends the run
    assert list((tmp_path / "cwd").iterdir()) == []  # no d3rlpy_logs, no ./mlflow.db


def test_flatten_params_truncates_and_skips_objects():
    flat = tracking.flatten_params(
        {"long": "x" * 7000, "obj": object(), "n": np.int64(3), "nested": {"k": None}}
    )
    assert flat == {"long": "x" * 6000, "n": "3", "nested.k": "None"}


def test_parent_and_child_runs(store, tmp_path):
    uri, exp_id = store
    parent = tracking.start_run(uri, exp_id, "study", {"rlformulate.study": "study"})
    first = tracking.start_run(
        uri, exp_id, "study/S_orig/0", {"rlformulate.candidate": "S_orig"}, parent_run_id=parent
    )
    second = tracking.start_run(
        uri, exp_id, "study/S_less/0", {"rlformulate.candidate": "S_less"}, parent_run_id=parent
    )
    tracking.start_run(uri, exp_id, "unrelated", {})  # not a child: must not be listed

    tracking.log_params(uri, first, {"train": {"n_steps": 20, "lr": 1e-4}})
    tracking.log_metrics(uri, first, {"ope.fqe.value": 1.5, "gt.return_mean": -3.0})
    tracking.end_run(uri, first)
    tracking.end_run(uri, second, status="FAILED")
    tracking.set_tags(uri, parent, {"rlformulate.selected": "S_orig"})
    tracking.log_dict(uri, parent, {"ranking": ["S_orig", "S_less"]}, "ranking.json")
    with pytest.raises(ValueError, match="FINISHED"):
        tracking.end_run(uri, parent, status="DONE")

    children = tracking.child_runs(uri, exp_id, parent)
    assert [(c["run_id"], c["run_name"], c["status"]) for c in children] == [
        (first, "study/S_orig/0", "FINISHED"),
        (second, "study/S_less/0", "FAILED"),
    ]
    assert children[0]["tags"]["rlformulate.candidate"] == "S_orig"
    assert children[0]["metrics"] == {"ope.fqe.value": 1.5, "gt.return_mean": -3.0}
    assert [c["run_id"] for c in tracking.child_runs(uri, exp_id, parent, "FAILED")] == [second]

    client = mlflow.MlflowClient(uri)
    assert client.get_run(first).data.params == {"train.n_steps": "20", "train.lr": "0.0001"}
    parent_run = client.get_run(parent)
    assert parent_run.data.tags["rlformulate.selected"] == "S_orig"
    local = client.download_artifacts(parent, "ranking.json", str(tmp_path))
    assert json.loads(Path(local).read_text()) == {"ranking": ["S_orig", "S_less"]}


def _saved_policy(algo, path: Path) -> Path:
    path.mkdir(parents=True)
    algo.save(str(path / "policy.d3"))
    sha = "sha256:" + hashlib.sha256((path / "policy.d3").read_bytes()).hexdigest()  # as save_policy records
    (path / "policy.json").write_text(json.dumps({"features": FEATURES, "action_size": 2, "sha256": sha}))
    return path


def test_a_winning_baseline_registers_no_champion_but_names_the_best_trained_candidate(store, tmp_path):
    from rlformulate.runs.fan_in import register_champion

    uri, exp_id = store
    algo, _, _ = _fit_tiny(d3rlpy.logging.NoopAdapterFactory())
    entries = {n: {"name": n, "status": "finished", "mlflow_run_id": tracking.start_run(uri, exp_id, f"s/{n}/0", {}),
                   "policy_dir": str(_saved_policy(algo, tmp_path / n))} for n in ("S_a", "S_b", "S_c")}
    entries["S_c"]["status"] = "failed"  # a failed candidate is never registered, whatever its files
    entries["random"] = {"name": "random", "status": "finished", "mlflow_run_id": "r", "policy_dir": None}
    client = mlflow.MlflowClient(uri, registry_uri=uri)

    def study(selected, ranking):
        result = {"study": "s", "mlflow": {"tracking_uri": uri}, "candidates": list(entries.values()),
                  "selected": selected, "ranking": ranking}
        register_champion(result)
        return result

    def alias(name):
        try:
            return client.get_model_version_by_alias("s-policy", name)
        except mlflow.exceptions.MlflowException:
            return None

    first = study("S_b", ["S_b", "S_a", "random"])  # a trained winner: one version, both aliases
    assert first["champion"] == {"model": "s-policy", "alias": "champion", "version": "1"}
    assert first["best_trained"] == {"model": "s-policy", "alias": "best-trained", "version": "1", "candidate": "S_b"}
    assert alias("champion").run_id == alias("best-trained").run_id == entries["S_b"]["mlflow_run_id"]

    second = study("random", ["random", "S_c", "S_a", "S_b"])  # the baseline wins: no champion, not even the old one
    assert "champion" not in second and alias("champion") is None
    assert second["best_trained"]["candidate"] == "S_a" and second["best_trained"]["version"] == "2"
    assert alias("best-trained").run_id == entries["S_a"]["mlflow_run_id"]

    client.set_registered_model_alias("s-policy", "champion", "1")  # as an older execution left it
    entries["S_a"]["status"] = entries["S_b"]["status"] = "failed"  # nothing trained finished, the baseline won
    assert "best_trained" not in study("random", ["random"]) and alias("best-trained").version in (2, "2")
    assert alias("champion") is None


def test_register_policy_round_trip(store, tmp_path, monkeypatch):
    uri, exp_id = store
    run_id = tracking.start_run(uri, exp_id, "study/S_orig/0", {})
    algo, _, obs = _fit_tiny(d3rlpy.logging.NoopAdapterFactory())
    model_dir = tmp_path / "policy"
    model_dir.mkdir()
    algo.save(str(model_dir / "policy.d3"))
    sha = "sha256:" + hashlib.sha256((model_dir / "policy.d3").read_bytes()).hexdigest()  # as save_policy records
    (model_dir / "policy.json").write_text(json.dumps({"features": FEATURES, "action_size": 2, "sha256": sha}))

    elsewhere = f"sqlite:///{tmp_path}/elsewhere.db"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", elsewhere)
    version = tracking.register_policy(uri, run_id, model_dir, "study-policy")
    assert os.environ["MLFLOW_TRACKING_URI"] == elsewhere  # the global URI is restored
    assert mlflow.get_tracking_uri() == elsewhere

    assert version == "1"
    client = mlflow.MlflowClient(uri, registry_uri=uri)
    # ModelVersion.version is an int in the SQL store; register_policy returns str.
    assert str(client.get_model_version_by_alias("study-policy", "champion").version) == "1"
    (logged,) = client.search_logged_models(experiment_ids=[exp_id])
    assert logged.source_run_id == run_id
    assert client.get_model_version("study-policy", version).source == f"models:/{logged.model_id}"
    assert list((tmp_path / "cwd").iterdir()) == []  # nothing went to a default store
    assert client.get_run(run_id).info.status == "RUNNING"  # logging a model does not end it

    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("MLFLOW_REGISTRY_URI", uri)
    loaded = mlflow.pyfunc.load_model("models:/study-policy@champion")
    rng = np.random.default_rng(1)
    frame = pd.DataFrame(
        {"extra": rng.normal(size=200), "c": obs[:, 2], "a": obs[:, 0], "b": obs[:, 1]}
    )
    actions = loaded.predict(frame)
    np.testing.assert_array_equal(actions, algo.predict(obs))
    assert actions.dtype.kind == "i"
    with pytest.raises(KeyError, match="'b'"):
        loaded.predict(frame.drop(columns="b"))


def test_a_continued_child_run_names_the_worker_that_continues_it(store):
    """The state-space study trains in one task and assesses in another, maybe on another worker."""
    from rlformulate import load_config
    from rlformulate.runs.child_runs import TrackingHandle, in_child_run

    uri, exp_id = store
    cfg = load_config(Path(__file__).parents[2] / "configs/lunarlander/state_space.quick.yaml")
    parent = tracking.start_run(uri, exp_id, "study", {})
    trainer = TrackingHandle(uri, exp_id, parent, tags=(("rlformulate.worker", "tcp://a:1"),))
    assessor = TrackingHandle(uri, exp_id, parent, tags=(("rlformulate.worker", "tcp://b:2"),))
    first = in_child_run(cfg, "S_orig", trainer, "k", lambda rec: {"name": "S_orig"}, keep_open=True)
    run_id = first["mlflow_run_id"]
    assert tracking.get_run_info(uri, run_id)["status"] == "RUNNING"
    in_child_run(cfg, "S_orig", assessor, "k", lambda rec: {"name": "S_orig"}, run_id=run_id)
    info = tracking.get_run_info(uri, run_id)
    assert info["status"] == "FINISHED"
    assert info["tags"]["rlformulate.worker"] == "tcp://b:2"
    assert info["tags"]["rlformulate.worker.earlier"] == "tcp://a:1"
    in_child_run(cfg, "S_orig", assessor, "k", lambda rec: {"name": "S_orig"}, run_id=run_id)  # same worker again
    assert tracking.get_run_info(uri, run_id)["tags"]["rlformulate.worker.earlier"] == "tcp://a:1"
