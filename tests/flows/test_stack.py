"""The team stack of docker-compose.yml, natively on loopback: PostgreSQL, Prefect and MLflow servers, a worker.

There is no Docker engine here, so the compose services' own commands and environments (read
from docker-compose.yml, with its interpolation) run as processes: a throwaway PostgreSQL
cluster, `prefect server start` on it, `mlflow server` on it with `--serve-artifacts`, and
`prefect worker start` of type process in a working directory of its own. A quick study is
deployed from prefect.yaml and run through them.

Both servers ask for credentials, as the compose file sets them from .env: MLflow's basic-auth
app (its admin user created at first start with the password from .env) and Prefect's
PREFECT_SERVER_API_AUTH_STRING. A request without them gets 401; the study, with them, finishes.
"""

import base64
import json
import os
import secrets
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from prefect.client.orchestration import get_client
from prefect.deployments import run_deployment
from prefect.settings import PREFECT_API_AUTH_STRING, PREFECT_API_URL, temporary_settings

from tests.flows.stack import (
    ROOT,
    compose,
    free_port,
    interpolate,
    postgres_cluster,
    service,
    service_command,
    service_environment,
    wait_http,
)
from tests.flows.tiny import TINY

pytestmark = pytest.mark.slow
DEPLOYMENT = "scheduled-study/lunarlander-state-space-quick"
CREDENTIALS = {"MLFLOW_TRACKING_USERNAME": "admin", "MLFLOW_TRACKING_PASSWORD": secrets.token_urlsafe(16),
               "MLFLOW_FLASK_SERVER_SECRET_KEY": secrets.token_hex(32),
               "PREFECT_API_AUTH_STRING": f"rlformulate:{secrets.token_urlsafe(16)}"}


def test_quick_study_through_postgres_prefect_mlflow_and_a_process_worker(tmp_path):
    prefect = [str(Path(sys.executable).parent / "prefect"), "--no-prompt"]
    with postgres_cluster() as (pg_port, password, sql):
        env = {"POSTGRES_USER": "postgres", "POSTGRES_PASSWORD": password, "POSTGRES_HOST": "127.0.0.1",
               "DB_PORT": str(pg_port), "BIND_HOST": "127.0.0.1", "PREFECT_HOST": "127.0.0.1",
               "PREFECT_PORT": str(free_port()), "MLFLOW_HOST": "127.0.0.1", "MLFLOW_PORT": str(free_port()),
               "MLFLOW_ARTIFACTS": str(tmp_path / "mlflow-artifacts"), "MLFLOW_AUTH_DIR": str(tmp_path / "mlflow-auth"),
               "MLFLOW_WORKERS": "1",  # 2 cores: four basic-auth workers take a minute to start
               **CREDENTIALS}  # what .env gives docker compose
        server_env = {**service_environment("prefect-server", env), "PREFECT_HOME": str(tmp_path / "server-home")}
        assert server_env["PREFECT_SERVER_DATABASE_CONNECTION_URL"].startswith("postgresql+asyncpg://postgres:")
        assert server_env["PREFECT_SERVER_API_AUTH_STRING"] == CREDENTIALS["PREFECT_API_AUTH_STRING"]
        mlflow_env = service_environment("mlflow", env)
        assert mlflow_env["MLFLOW_AUTH_ADMIN_PASSWORD"] == CREDENTIALS["MLFLOW_TRACKING_PASSWORD"]
        auth_dir = Path(interpolate(compose()["services"]["mlflow"]["working_dir"], env))
        auth_dir.mkdir()
        worker_env = service_environment("worker", env)
        api, tracking = worker_env["PREFECT_API_URL"], worker_env["MLFLOW_TRACKING_URI"]
        (tmp_path / "worker").mkdir()
        worker_env |= {"PREFECT_HOME": str(tmp_path / "worker-home"), "PREFECT_WORKER_QUERY_SECONDS": "2"}
        with service(service_command("prefect-server", env), server_env, tmp_path / "prefect.log") as ps, \
                service(service_command("mlflow", env), mlflow_env, tmp_path / "mlflow.log", cwd=auth_dir) as ms:
            wait_http(f"{api}/health", ps, tmp_path / "prefect.log")  # the health checks need no credentials
            wait_http(f"{tracking}/health", ms, tmp_path / "mlflow.log")
            _strangers_are_kept_out(api, tracking)
            assert (auth_dir / "basic_auth.db").is_file()  # the user store, in the compose file's mlflow-auth volume
            cli = {**os.environ, "PREFECT_API_URL": api, "PREFECT_HOME": str(tmp_path / "cli-home"),
                   "PREFECT_API_AUTH_STRING": CREDENTIALS["PREFECT_API_AUTH_STRING"]}
            for args in (["work-pool", "create", "rlformulate", "--type", "process"],  # as docs/guides/scheduling.md says
                         ["deploy", "-n", DEPLOYMENT.split("/")[1]]):
                done = subprocess.run([*prefect, *args], cwd=ROOT, env=cli, capture_output=True, text=True, timeout=300)
                assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
            with service(service_command("worker", env), worker_env, tmp_path / "worker.log", cwd=tmp_path / "worker"):
                out = tmp_path / "worker-outputs"
                with temporary_settings(updates={PREFECT_API_URL: api,
                                                 PREFECT_API_AUTH_STRING: CREDENTIALS["PREFECT_API_AUTH_STRING"]}):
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


def _status(url: str, auth: str | None = None, body: bytes | None = None) -> int:
    """The HTTP status of a GET (or a JSON POST of ``body``), with basic credentials ``user:password`` if given."""
    request = urllib.request.Request(url, data=body, headers={"Content-Type": "application/json"} if body else {})
    if auth is not None:
        request.add_header("Authorization", "Basic " + base64.b64encode(auth.encode()).decode())
    try:
        with urllib.request.urlopen(request, timeout=60) as response:  # a login hashes the password (PBKDF2)
            return response.status
    except urllib.error.HTTPError as err:
        return err.code


def _strangers_are_kept_out(api: str, tracking: str) -> None:
    """401 without credentials, or with wrong ones; 200 with those from .env. MLflow's admin does not have the
    password older MLflow versions shipped (password1234): .env's replaced it when the user store was made."""
    flows, experiments = f"{api}/flows/filter", f"{tracking}/api/2.0/mlflow/experiments/search?max_results=1"
    user, password = CREDENTIALS["MLFLOW_TRACKING_USERNAME"], CREDENTIALS["MLFLOW_TRACKING_PASSWORD"]
    assert _status(flows, body=b"{}") == 401
    assert _status(flows, "rlformulate:wrong-password", b"{}") == 401
    assert _status(flows, CREDENTIALS["PREFECT_API_AUTH_STRING"], b"{}") == 200
    assert _status(experiments) == 401
    assert _status(experiments, f"{user}:password1234") == 401
    assert _status(experiments, f"{user}:{password}x") == 401
    assert _status(experiments, f"{user}:{password}") == 200


def _wait(run_id, log: Path, timeout: float = 420):
    deadline = time.monotonic() + timeout
    with get_client(sync_client=True) as client:
        while True:
            state = client.read_flow_run(run_id).state
            if state and state.is_final():
                return state
            assert time.monotonic() < deadline, f"{state}\n{log.read_text()[-4000:]}"
            time.sleep(2)
