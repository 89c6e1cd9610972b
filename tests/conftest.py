import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, settings
from hypothesis.database import DirectoryBasedExampleDatabase

from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import LoggedDataset, fingerprint_frame, validate_frame

FEATURES = ["a", "b", "c"]

# Hypothesis profiles. "ci" (the default) is fixed: derandomized, no example database, 100 examples a test, so
# every CI run tests the same inputs. "fuzz" (HYPOTHESIS_PROFILE=fuzz, `make fuzz`) draws new random inputs each
# run, FUZZ_EXAMPLES a test (default 1000), and keeps the failing ones in .hypothesis/examples to replay first.
settings.register_profile("ci", max_examples=100, derandomize=True, database=None, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("fuzz", max_examples=int(os.environ.get("FUZZ_EXAMPLES", "1000")), derandomize=False,
                          database=DirectoryBasedExampleDatabase(Path(__file__).resolve().parents[1] / ".hypothesis"
                                                                 / "examples"),
                          deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_configure(config):
    """Under pytest-xdist (``make test`` runs two workers on two cores) each worker trains on one torch thread:
    two workers of two threads each oversubscribe the cores, and OpenMP's spinning threads then slow everything."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        torch.set_num_threads(1)


# The longest test files (their tests' total time in `make test`, 2026-12-20), in that order, before every other
# file. `make test` runs `-n 2 --dist loadfile`: xdist hands whole files to the two workers in collection order, so a
# long file collected last (the compose-stack test, tests/flows/test_stack.py) ran alone for its last 3 minutes
# while the other core idled. Longest first keeps both cores busy to the end; the rest keep their order. (xdist's
# own default, --loadscope-reorder, sorts files by their number of tests, which puts that one-test file last:
# the Makefile turns it off with --no-loadscope-reorder.)
LONGEST_FIRST = (
    "tests/flows/test_stack.py", "tests/flows/test_dask_cluster.py", "tests/flows/test_search_flow.py",
    "tests/flows/test_schedules.py",
    "tests/flows/test_state_space_flow.py", "tests/flows/test_concurrent_studies.py",
    "tests/flows/test_reproducibility.py", "tests/flows/test_cli_run.py", "tests/flows/test_dask.py",
    "tests/flows/test_failures.py", "tests/flows/test_mlflow_ui.py",
)


def pytest_collection_modifyitems(config, items):
    """Collect the files of ``LONGEST_FIRST`` first, in its order (a stable sort: each file's tests keep theirs)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}

    def key(item):
        return rank.get(Path(str(item.fspath)).resolve().relative_to(config.rootpath).as_posix(), len(rank))

    items.sort(key=key)


def make_frame(lengths=(3, 4), ends=("terminal", "truncated"), action_size=4, seed=0) -> pd.DataFrame:
    """A small valid logged table: episodes of the given lengths and end kinds."""
    rng = np.random.default_rng(seed)
    rows = []
    for ep, (n, end) in enumerate(zip(lengths, ends)):
        for t in range(n):
            last = t == n - 1
            rows.append({
                "episode": ep, "step": t,
                **{f: float(rng.normal()) for f in FEATURES},
                "action": int(rng.integers(0, 2)),  # only actions 0 and 1 appear
                "r.progress": 1.0, "r.cost": -0.5, "r.goal": 10.0 if (last and end == "terminal") else 0.0,
                "terminal": last and end == "terminal", "truncated": last and end == "truncated",
                "behavior_prob": 0.5, "behavior_policy": "test",
            })
    return pd.DataFrame(rows)


@pytest.fixture
def schema() -> TableSchemaConfig:
    return TableSchemaConfig(
        features={"g1": ["a", "b"], "g2": ["c"]},
        reward_components=["progress", "cost", "goal"],
        action_size=4,
    )


@pytest.fixture
def dataset(schema, tmp_path) -> LoggedDataset:
    frame = make_frame()
    validate_frame(frame, schema, "test")
    return LoggedDataset(frame, schema, tmp_path / "d.parquet", fingerprint_frame(frame, schema))


@pytest.fixture(scope="session")
def prefect_api():
    """One real (ephemeral, in-process) Prefect API for all flow tests."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=90):
        yield


@pytest.fixture
def shared_api(prefect_api, monkeypatch):
    """The ``rlformulate`` subprocesses a test starts use this worker's one Prefect API (``$PREFECT_API_URL``).

    Without it each CLI run starts a temporary server in a new ``PREFECT_HOME`` and migrates its
    database first: about 25 s per run, most of it CPU. Tests of the embedded default itself
    (``test_cli_run``, the local Dask cluster's shared API in ``test_dask``) do not use this.
    """
    from prefect.settings import PREFECT_API_URL

    monkeypatch.setenv("PREFECT_API_URL", PREFECT_API_URL.value())
    return PREFECT_API_URL.value()
