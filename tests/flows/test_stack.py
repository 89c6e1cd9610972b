"""The team stack of docker-compose.yml, natively on loopback: PostgreSQL, Prefect and MLflow servers, a worker.

There is no Docker engine here, so the compose services' own commands and environments (read
from docker-compose.yml, with its interpolation) run as processes: a throwaway PostgreSQL
cluster, `prefect server start` on it, `mlflow server` on it with `--serve-artifacts`, and
`prefect worker start` of type process in a working directory of its own. A quick study is
deployed from prefect.yaml and run through them.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from prefect.client.orchestration import get_client
from prefect.deployments import run_deployment
from prefect.settings import PREFECT_API_URL, temporary_settings

from tests.flows.stack import (
    ROOT,
    free_port,
    postgres_cluster,
    service,
    service_command,
    service_environment,
    wait_http,
)
from tests.flows.tiny import TINY

pytestmark = pytest.mark.slow
DEPLOYMENT = "scheduled-study/lunarlander-state-space-quick"


def test_quick_study_through_postgres_prefect_mlflow_and_a_process_worker(tmp_path):
    prefect = [str(Path(sys.executable).parent / "prefect"), "--no-prompt"]
    with postgres_cluster() as (pg_port, password, sql):
        env = {"POSTGRES_USER": "postgres", "POSTGRES_PASSWORD": password, "POSTGRES_HOST": "127.0.0.1",
               "DB_PORT": str(pg_port), "BIND_HOST": "127.0.0.1", "PREFECT_HOST": "127.0.0.1",
               "PREFECT_PORT": str(free_port()), "MLFLOW_HOST": "127.0.0.1", "MLFLOW_PORT": str(free_port()),
               "MLFLOW_ARTIFACTS": str(tmp_path / "mlflow-artifacts")}
        server_env = {**service_environment("prefect-server", env), "PREFECT_HOME": str(tmp_path / "server-home")}
        assert server_env["PREFECT_SERVER_DATABASE_CONNECTION_URL"].startswith("postgresql+asyncpg://postgres:")
        worker_env = service_environment("worker", env)
        api, tracking = worker_env["PREFECT_API_URL"], worker_env["MLFLOW_TRACKING_URI"]
        (tmp_path / "worker").mkdir()
        worker_env |= {"PREFECT_HOME": str(tmp_path / "worker-home"), "PREFECT_WORKER_QUERY_SECONDS": "2"}
        with service(service_command("prefect-server", env), server_env, tmp_path / "prefect.log") as ps, \
                service(service_command("mlflow", env), {}, tmp_path / "mlflow.log") as ms:
            wait_http(f"{api}/health", ps, tmp_path / "prefect.log")
            wait_http(f"{tracking}/health", ms, tmp_path / "mlflow.log")
            cli = {**os.environ, "PREFECT_API_URL": api, "PREFECT_HOME": str(tmp_path / "cli-home")}
            for args in (["work-pool", "create", "rlformulate", "--type", "process"],  # as docs/guides/scheduling.md says
                         ["deploy", "-n", DEPLOYMENT.split("/")[1]]):
                done = subprocess.run([*prefect, *args], cwd=ROOT, env=cli, capture_output=True, text=True, timeout=300)
                assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
            with service(service_command("worker", env), worker_env, tmp_path / "worker.log", cwd=tmp_path / "worker"):
                out = tmp_path / "worker-outputs"
                with temporary_settings(updates={PREFECT_API_URL: api}):
                    run = run_deployment(DEPLOYMENT, timeout=0, parameters={
                        "overrides": TINY + ["name=stack-tiny"], "output_dir": str(out)})
                    state = _wait(run.id, tmp_path / "worker.log")
            assert state.type.value == "COMPLETED", f"{state}\n{(tmp_path / 'worker.log').read_text()[-4000:]}"

        # what the servers stored, read from PostgreSQL itself
        assert sql(f"SELECT state_type FROM flow_run WHERE id = '{run.id}'", db="prefect") == "COMPLETED"
        exp = sql("SELECT experiment_id FROM experiments WHERE name = 'stack-tiny'", db="mlflow")
        statuses = sql(f"SELECT status FROM runs WHERE experiment_id = {exp}", db="mlflow").split()
        assert statuses == ["FINISHED"] * 4  # the parent run and one child per candidate
        tags = sql(f"SELECT t.value FROM tags t JOIN runs r ON r.run_uuid = t.run_uuid WHERE r.experiment_id = {exp}"
                   " AND t.key = 'prefect.deployment'", db="mlflow")
        assert tags == "lunarlander-state-space-quick"
        assert sql("SELECT count(*) FROM model_versions WHERE name = 'stack-tiny-policy'", db="mlflow") == "1"

    # the artifacts went through the MLflow server, into its artifact store, not the worker's disk
    result = json.loads((out / "stack-tiny/result.json").read_text())
    assert result["mlflow"]["tracking_uri"] == tracking and result["prefect"]["deployment"] == DEPLOYMENT.split("/")[1]
    stored = {p.name for p in (tmp_path / "mlflow-artifacts").rglob("*") if p.is_file()}
    assert {"result.json", "ranking.json", "ope_vs_ground_truth.png", "policy.d3", "state_utilization.png"} <= stored
    assert not (out / "mlartifacts").exists()


def _wait(run_id, log: Path, timeout: float = 420):
    deadline = time.monotonic() + timeout
    with get_client(sync_client=True) as client:
        while True:
            state = client.read_flow_run(run_id).state
            if state and state.is_final():
                return state
            assert time.monotonic() < deadline, f"{state}\n{log.read_text()[-4000:]}"
            time.sleep(2)
