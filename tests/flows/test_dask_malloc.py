"""Dask workers keep glibc's malloc defaults: the nanny's MALLOC_TRIM_THRESHOLD_ makes torch training mmap every step."""

import os
from pathlib import Path

import dask
import pytest

from rlformulate.config.sections import RuntimeConfig
from rlformulate.flows.runtime import MALLOC_TRIM_KEY, dask_runner

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def _malloc_env() -> str | None:
    return os.environ.get("MALLOC_TRIM_THRESHOLD_")


@pytest.fixture
def environ():
    """A nanny copies its pre-spawn variables into this process's environment: put it back after."""
    saved = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(saved)


def test_the_local_clusters_workers_have_no_malloc_trim_threshold(environ):
    from distributed import Client, LocalCluster

    os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    with dask.config.set({MALLOC_TRIM_KEY: 65536}):  # Dask's own default, in case another test changed it
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            assert set(client.run(_malloc_env).values()) == {"65536"}  # what the runner has to undo
        os.environ.pop("MALLOC_TRIM_THRESHOLD_")  # the first nanny left it here, and workers inherit it
        runner = dask_runner(RuntimeConfig(task_runner="dask", dask={"n_workers": 1}))
        with LocalCluster(**runner.cluster_kwargs) as cluster, Client(cluster) as client:
            assert set(client.run(_malloc_env).values()) == {None}


def test_the_image_installs_the_same_setting_for_workers_it_starts():
    config = dask.config.collect(paths=[str(ROOT / "docker")], env={})
    assert config["distributed"]["nanny"]["pre-spawn-environ"]["MALLOC_TRIM_THRESHOLD_"] is None
    assert "COPY docker/dask.yaml /etc/dask/" in (ROOT / "Dockerfile").read_text()
