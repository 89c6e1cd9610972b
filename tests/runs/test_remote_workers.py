"""The dataset by content for workers that share no disk: published once per fingerprint, fetched and cached, checked."""

import pytest

from rlformulate.config.sections import DatasetConfig
from rlformulate.data.table import DatasetError, load_dataset
from rlformulate.runs.remote_workers import (
    cached_path,
    fetch_dataset,
    open_worker_dataset,
    publish_dataset,
    worker_dir,
)
from tests.conftest import make_frame


@pytest.fixture
def table(tmp_path, schema):
    path = tmp_path / "flow/datasets/test-1234/dataset.parquet"
    path.parent.mkdir(parents=True)
    make_frame().to_parquet(path)
    path.with_name("schema.json").write_text(schema.model_dump_json())
    return load_dataset(path)


FILE = DatasetConfig(source="file", path="unused.parquet")  # the schema from the table's schema.json


@pytest.fixture
def store(tmp_path):
    return f"sqlite:///{tmp_path / 'mlflow.db'}", (tmp_path / "mlartifacts").as_uri()


def test_published_once_per_fingerprint_and_fetched_into_the_cache(table, store, tmp_path, monkeypatch):
    uri, art = store
    first = publish_dataset(table, uri, art)
    assert publish_dataset(table, uri, art) == first  # the same run: logged once
    assert first["fingerprint"] == table.fingerprint and first["file"] == "dataset.parquet"

    monkeypatch.setenv("RLFORMULATE_CACHE_DIR", str(tmp_path / "worker-cache"))
    gone = tmp_path / "elsewhere/dataset.parquet"  # the flow's path, as a worker without its disk sees it
    got = open_worker_dataset(FILE, str(gone), first)
    assert got.path == cached_path(first) and str(got.path).startswith(str(tmp_path / "worker-cache/datasets/"))
    assert got.fingerprint == table.fingerprint and got.frame.equals(table.frame)
    assert (got.path.parent / "schema.json").is_file()
    # a path the worker sees is read in place, and a cached table is not fetched again
    assert open_worker_dataset(FILE, str(table.path), first).path == table.path
    assert fetch_dataset({**first, "run_id": "no-such-run"}) == got.path


def test_a_cached_table_with_other_content_is_rejected(table, store, tmp_path, monkeypatch, schema):
    published = publish_dataset(table, *store)
    monkeypatch.setenv("RLFORMULATE_CACHE_DIR", str(tmp_path / "cache"))
    stale = cached_path(published)
    stale.parent.mkdir(parents=True)
    make_frame(seed=1).to_parquet(stale)
    stale.with_name("schema.json").write_text(schema.model_dump_json())
    with pytest.raises(DatasetError, match=f"not the published {published['fingerprint']}"):
        open_worker_dataset(FILE, str(tmp_path / "missing.parquet"), published)


def test_a_worker_writes_in_the_study_dir_only_if_it_sees_the_flow_s_record(tmp_path, monkeypatch):
    monkeypatch.setenv("RLFORMULATE_CACHE_DIR", str(tmp_path / "cache"))
    study = tmp_path / "outputs/my-study"
    study.mkdir(parents=True)  # a directory alone could be the worker's own doing
    assert worker_dir(str(study)) == tmp_path / "cache/work/my-study"
    (study / "run.json").write_text("{}")
    assert worker_dir(str(study)) == study


def test_a_prepared_file_is_published_by_sha256_fetched_once_and_checked(tmp_path, store, monkeypatch):
    from rlformulate.runs.remote_workers import publish_files, worker_file

    uri, art = store
    flow_file = tmp_path / "flow/outputs/study/behavior/mu-abc.npy"
    flow_file.parent.mkdir(parents=True)
    flow_file.write_bytes(b"\x93NUMPY probabilities")
    published = publish_files([flow_file], uri, art)
    assert publish_files([flow_file], uri, art) == published  # one run per content
    handle = published[str(flow_file)]
    assert handle["sha256"].startswith("sha256:") and handle["file"] == "mu-abc.npy"

    monkeypatch.setenv("RLFORMULATE_CACHE_DIR", str(tmp_path / "worker-cache"))
    assert worker_file(str(flow_file), handle) == str(flow_file)  # this machine sees the flow's path
    moved = tmp_path / "flow-gone/mu-abc.npy"  # as a worker without the flow's disk sees it
    local = worker_file(str(moved), handle)
    assert local.startswith(str(tmp_path / "worker-cache/files/")) and open(local, "rb").read() == flow_file.read_bytes()
    open(local, "wb").write(b"tampered")  # a cached copy with other content is refused, naming both hashes
    with pytest.raises(DatasetError, match=f"not the published {handle['sha256']}"):
        worker_file(str(moved), handle)
