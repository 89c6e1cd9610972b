import pytest


@pytest.fixture(scope="session")
def prefect_api():
    """One real (ephemeral, in-process) Prefect API for all flow tests."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=90):
        yield
