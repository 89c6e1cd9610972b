"""The team stack of docker-compose.yml, natively on loopback: PostgreSQL, Prefect and MLflow servers, a worker.

There is no Docker engine here, so the compose services' own commands and environments (read
from docker-compose.yml, with its interpolation) run as processes: a throwaway PostgreSQL
cluster, `prefect server start` on it, `mlflow server` on it with `--serve-artifacts`, and
`prefect worker start` of type process in a working directory of its own. Tiny studies are
deployed from prefect.yaml and run through them.

One stack serves every test of this file (a module fixture: starting it takes about a minute):

- strangers: both servers ask for credentials, as the compose file sets them from .env (MLflow's
  basic-auth app, its admin user created at first start with the password from .env; Prefect's
  PREFECT_SERVER_API_AUTH_STRING). A request without them gets 401;
- load: six studies submitted at once to the work pool, whose concurrency limit is 2; they are
  also the happy path (artifacts through the server, tags, the registered policy);
- faults, each during a study of three candidates: MLflow killed and back 30 s later, the Prefect
  server restarted, PostgreSQL restarted, the worker killed mid-candidate. Each study completes
  (or `rlformulate rerun` completes it), with one FINISHED child run per candidate, nothing left
  RUNNING, and nothing that had finished trained again. docs/guides/scheduling.md ("When a server
  or the worker fails") says what a user sees in each case.
"""

import base64
import json
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from prefect.client.orchestration import get_client
from prefect.deployments import run_deployment
from prefect.settings import (
    PREFECT_API_AUTH_STRING,
    PREFECT_API_URL,
    temporary_settings,
)

from tests.flows.stack import (
    ROOT,
    Cluster,
    Server,
    compose,
    free_port,
    interpolate,
    postgres_cluster,
    service_command,
    service_environment,
    session_usage,
    wait_http,
)
from tests.flows.tiny import TINY

pytestmark = pytest.mark.slow
DEPLOYMENT = "scheduled-study/lunarlander-state-space-quick"
CANDIDATES = ("S_orig", "S_more", "S_less")
CREDENTIALS = {"MLFLOW_TRACKING_USERNAME": "admin", "MLFLOW_TRACKING_PASSWORD": secrets.token_urlsafe(16),
               "MLFLOW_FLASK_SERVER_SECRET_KEY": secrets.token_hex(32),
               "PREFECT_API_AUTH_STRING": f"rlformulate:{secrets.token_urlsafe(16)}"}
POOL_LIMIT = 2
LOAD_STUDIES = 6
LOAD_BUDGET_S = 300  # issue 36's budget for the load test: its wall time is recorded (record_property, printed) and
# reported in the notes, not asserted (speed is measured by benchmarks, not timed tests: a shared machine once took
# 330 s here). The waits time out at LOAD_HANG_S, which only catches a hang.
LOAD_HANG_S = 3 * LOAD_BUDGET_S
# smaller still than TINY: ten studies run on this stack. One candidate at a time in the flow run's process
# (no process pool to spawn per study), one epoch each, a short bootstrap and one rollout.
STUDY = TINY + ["runtime.task_runner=thread", "runtime.max_workers=1",
                "train.n_steps=100", "train.n_steps_per_epoch=100", "ope.fqe.n_steps=100",
                "ope.fqe.n_steps_per_epoch=100", "ope.bootstrap.n_resamples=100", "ope.bootstrap.p_best_replicates=100",
                "ground_truth.episodes=1", "ground_truth.n_envs=1"]


@dataclass
class Stack:
    tmp: Path
    cluster: Cluster
    prefect: Server
    mlflow: Server
    worker: Server
    api: str
    tracking: str
    out: Path  # the compose file's outputs volume: every study's output directory
    cli: dict[str, str]  # what `docker compose run --rm worker ...` has: the worker's environment
    runs: dict[str, str] = field(default_factory=dict)  # study name -> its deployment's flow run id

    def sql(self, statement: str, db: str) -> str:
        return self.cluster.sql(statement, db=db)

    def submit(self, name: str, seed: int) -> str:
        """A deployment run of the tiny study ``name`` with its own seed (so its own candidate keys)."""
        with self.settings():
            run = run_deployment(DEPLOYMENT, timeout=0, parameters={
                "overrides": STUDY + [f"name={name}", f"seed={seed}"],
                "output_dir": str(self.out)})
        self.runs[name] = str(run.id)
        return str(run.id)

    def settings(self):
        return temporary_settings(updates={PREFECT_API_URL: self.api,
                                           PREFECT_API_AUTH_STRING: CREDENTIALS["PREFECT_API_AUTH_STRING"]})

    def state(self, run_id: str):
        with self.settings(), get_client(sync_client=True) as client:
            return client.read_flow_run(run_id).state

    def wait(self, run_id: str, timeout: float = 420):
        deadline = time.monotonic() + timeout
        while True:
            state = self.state(run_id)
            if state and state.is_final():
                return state
            assert time.monotonic() < deadline, f"{state}\n{self.logs()}"
            time.sleep(2)

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(self.tmp.glob("*.log")))

    def mlflow_runs(self, study: str) -> list[dict]:
        """The study's MLflow runs, read from PostgreSQL (so also while the MLflow server is down), oldest first."""
        rows = self.sql(
            "SELECT r.run_uuid, r.status, coalesce(p.value, ''), coalesce(c.value, '') FROM runs r"
            " JOIN experiments e ON e.experiment_id = r.experiment_id"
            " LEFT JOIN tags p ON p.run_uuid = r.run_uuid AND p.key = 'mlflow.parentRunId'"
            " LEFT JOIN tags c ON c.run_uuid = r.run_uuid AND c.key = 'rlformulate.candidate'"
            f" WHERE e.name = '{study}' AND r.lifecycle_stage = 'active' ORDER BY r.start_time", db="mlflow")
        return [dict(zip(("id", "status", "parent", "candidate"), row.split("|"))) for row in rows.splitlines()]

    def when_training(self, study: str, timeout: float = 300) -> list[dict]:
        """Wait until a candidate of ``study`` runs (its child run is RUNNING); its runs then."""
        deadline = time.monotonic() + timeout
        while True:
            runs = self.mlflow_runs(study)
            if any(r["parent"] and r["status"] == "RUNNING" for r in runs):
                return runs
            assert time.monotonic() < deadline, f"{study}: no candidate started in {timeout} s\n{self.logs()}"
            time.sleep(0.5)

    def rerun(self, study: str) -> subprocess.CompletedProcess:
        """``rlformulate rerun outputs/<study>`` where the worker runs (``docker compose run --rm worker ...``)."""
        return subprocess.run([str(Path(sys.executable).parent / "rlformulate"), "rerun", str(self.out / study)],
                              cwd=self.tmp / "worker", env=self.cli, capture_output=True, text=True, timeout=600, check=False)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp, began = tmp_path_factory.mktemp("stack"), time.monotonic()
    prefect = [str(Path(sys.executable).parent / "prefect"), "--no-prompt"]
    with postgres_cluster() as cluster:
        env = {"POSTGRES_USER": "postgres", "POSTGRES_PASSWORD": cluster.password, "POSTGRES_HOST": "127.0.0.1",
               "DB_PORT": str(cluster.port), "BIND_HOST": "127.0.0.1", "PREFECT_HOST": "127.0.0.1",
               "PREFECT_PORT": str(free_port()), "MLFLOW_HOST": "127.0.0.1", "MLFLOW_PORT": str(free_port()),
               "MLFLOW_ARTIFACTS": str(tmp / "mlflow-artifacts"), "MLFLOW_AUTH_DIR": str(tmp / "mlflow-auth"),
               "MLFLOW_WORKERS": "1",  # 2 cores: four basic-auth workers take a minute to start
               "MLFLOW_AUTH_CONFIG": str(ROOT / "docker/mlflow-auth.ini"),  # the file compose mounts
               **CREDENTIALS}  # what .env gives docker compose
        server_env = {**service_environment("prefect-server", env), "PREFECT_HOME": str(tmp / "server-home")}
        assert server_env["PREFECT_SERVER_DATABASE_CONNECTION_URL"].startswith("postgresql+asyncpg://postgres:")
        assert server_env["PREFECT_SERVER_API_AUTH_STRING"] == CREDENTIALS["PREFECT_API_AUTH_STRING"]
        mlflow_env = service_environment("mlflow", env)
        assert mlflow_env["MLFLOW_AUTH_ADMIN_PASSWORD"] == CREDENTIALS["MLFLOW_TRACKING_PASSWORD"]
        auth_dir = Path(interpolate(compose()["services"]["mlflow"]["working_dir"], env))
        auth_dir.mkdir()
        worker_env = service_environment("worker", env)
        api, tracking = worker_env["PREFECT_API_URL"], worker_env["MLFLOW_TRACKING_URI"]
        (tmp / "worker").mkdir()
        worker_env |= {"PREFECT_HOME": str(tmp / "worker-home"), "PREFECT_WORKER_QUERY_SECONDS": "2"}
        with Server(service_command("prefect-server", env), server_env, tmp / "prefect.log") as ps, \
                Server(service_command("mlflow", env), mlflow_env, tmp / "mlflow.log", cwd=auth_dir) as ms:
            wait_http(f"{api}/health", ps.proc, ps.log)  # the health checks need no credentials
            wait_http(f"{tracking}/health", ms.proc, ms.log)
            print(f"\nstack: servers up in {time.monotonic() - began:.0f} s")
            cli = {**os.environ, "PREFECT_API_URL": api, "PREFECT_HOME": str(tmp / "cli-home"),
                   "PREFECT_API_AUTH_STRING": CREDENTIALS["PREFECT_API_AUTH_STRING"]}
            for args in (["work-pool", "create", "rlformulate", "--type", "process"],  # as docs/guides/scheduling.md says
                         ["work-pool", "set-concurrency-limit", "rlformulate", str(POOL_LIMIT)],
                         # the quick deployment's own limit (1: one run of one study at a time) would queue
                         # the six studies of the load test one behind the other
                         ["deploy", "-n", DEPLOYMENT.split("/")[1], "--concurrency-limit", str(LOAD_STUDIES)]):
                done = subprocess.run([*prefect, *args], cwd=ROOT, env=cli, capture_output=True, text=True, timeout=300)
                assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
            print(f"stack: deployed in {time.monotonic() - began:.0f} s")
            with Server(service_command("worker", env), worker_env, tmp / "worker.log", cwd=tmp / "worker") as wk:
                yield Stack(tmp, cluster, ps, ms, wk, api, tracking, tmp / "worker-outputs",
                            {**os.environ, **worker_env})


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


def test_strangers_are_kept_out(stack):
    """401 without credentials, or with wrong ones; 200 with those from .env. MLflow's admin does not have the
    password older MLflow versions shipped (password1234): .env's replaced it when the user store was made."""
    flows, experiments = f"{stack.api}/flows/filter", f"{stack.tracking}/api/2.0/mlflow/experiments/search?max_results=1"
    user, password = CREDENTIALS["MLFLOW_TRACKING_USERNAME"], CREDENTIALS["MLFLOW_TRACKING_PASSWORD"]
    assert _status(flows, body=b"{}") == 401
    assert _status(flows, "rlformulate:wrong-password", b"{}") == 401
    assert _status(flows, CREDENTIALS["PREFECT_API_AUTH_STRING"], b"{}") == 200
    assert _status(experiments) == 401
    assert _status(experiments, f"{user}:password1234") == 401
    assert _status(experiments, f"{user}:{password}x") == 401
    assert _status(experiments, f"{user}:{password}") == 200
    assert (stack.mlflow.cwd / "basic_auth.db").is_file()  # the user store, in the compose file's mlflow-auth volume


SERVERS = ("prefect", "mlflow", "postgres")


def _leaders(stack: Stack) -> dict[str, int]:
    return {"prefect": stack.prefect.proc.pid, "mlflow": stack.mlflow.proc.pid, "postgres": stack.cluster.postmaster()}


def _sampler(stack: Stack, run_ids: list[str], stop: threading.Event, peak: dict) -> None:
    """Every second until ``stop``: each server's memory (the peak kept) and how many of ``run_ids`` run at once."""
    ids = ", ".join(f"'{i}'" for i in run_ids)
    while not stop.is_set():
        for name, leader in _leaders(stack).items():
            rss, pss, _ = session_usage(leader)
            peak[name] = (max(peak.get(name, (0, 0))[0], rss), max(peak.get(name, (0, 0))[1], pss))
        running = int(stack.sql(f"SELECT count(*) FROM flow_run WHERE id IN ({ids}) AND state_type = 'RUNNING'",
                                db="prefect"))
        peak["running"] = max(peak.get("running", 0), running)
        stop.wait(1.0)


def test_six_studies_at_once_under_a_pool_limit_of_two(stack, record_property):
    names = [f"load-{i}" for i in range(1, LOAD_STUDIES + 1)]
    cpu0 = {k: session_usage(pid)[2] for k, pid in _leaders(stack).items()}
    start = time.monotonic()
    ids = [stack.submit(name, seed=i) for i, name in enumerate(names)]
    peak, stop = {}, threading.Event()
    sampler = threading.Thread(target=_sampler, args=(stack, ids, stop, peak), daemon=True)
    sampler.start()
    try:
        states = [stack.wait(i, timeout=LOAD_HANG_S) for i in ids]
    finally:
        stop.set()
        sampler.join()
    wall = time.monotonic() - start
    cpu = {k: session_usage(pid)[2] - cpu0[k] for k, pid in _leaders(stack).items()}
    figures = {"wall_s": round(wall, 1), "max_running": peak["running"],
               **{f"{k}_peak_{m}_mib": round(peak[k][j] / 2**20) for k in SERVERS for j, m in enumerate(("rss", "pss"))},
               **{f"{k}_cpu_s": round(cpu[k], 1) for k in SERVERS}}
    record_property("load", figures)
    print(f"\nload: {json.dumps(figures)}")
    assert [s.type.value for s in states] == ["COMPLETED"] * LOAD_STUDIES, f"{states}\n{stack.logs()}"
    assert peak["running"] == POOL_LIMIT  # two at a time, never more

    # the counts agree: Prefect's flow runs (each deployment run and its study subflow), MLflow's runs, the outputs
    quoted = ", ".join(f"'{i}'" for i in ids)
    subflows = stack.sql("SELECT f.id FROM flow_run f JOIN task_run t ON f.parent_task_run_id = t.id"
                         f" WHERE t.flow_run_id IN ({quoted}) AND f.state_type = 'COMPLETED'", db="prefect").split()
    assert len(subflows) == LOAD_STUDIES
    results = {name: json.loads((stack.out / name / "result.json").read_text()) for name in names}
    assert {r["prefect"]["flow_run_id"] for r in results.values()} == set(subflows)
    assert sorted(p.parent.name for p in stack.out.glob("load-*/result.json")) == names
    parents = set()
    for name, run_id in zip(names, ids):
        _prefect_whole(stack, run_id)
        parent = _whole(stack, name)
        assert results[name]["mlflow"]["parent_run_id"] == parent
        parents.add(parent)
        assert stack.sql(f"SELECT count(*) FROM model_versions WHERE name = '{name}-policy'", db="mlflow") == "1"
    assert len(parents) == LOAD_STUDIES  # each its own parent run

    # the happy path, on one of them: the deployment's tag, and artifacts through the server, not the worker's disk
    exp = stack.sql("SELECT experiment_id FROM experiments WHERE name = 'load-1'", db="mlflow")
    tags = stack.sql(f"SELECT t.value FROM tags t JOIN runs r ON r.run_uuid = t.run_uuid WHERE r.experiment_id = {exp}"
                     " AND t.key = 'prefect.deployment'", db="mlflow")
    assert tags == "lunarlander-state-space-quick"
    result = results["load-1"]
    assert result["mlflow"]["tracking_uri"] == stack.tracking
    assert result["prefect"]["deployment"] == DEPLOYMENT.split("/")[1]
    stored = {p.name for p in (stack.tmp / "mlflow-artifacts").rglob("*") if p.is_file()}
    assert {"result.json", "ranking.json", "ope_vs_ground_truth.png", "policy.d3", "state_utilization.png"} <= stored
    assert not (stack.out / "mlartifacts").exists()


def _whole(stack: Stack, study: str, kept: dict[str, str] | None = None) -> str:
    """The study's record is whole: one FINISHED parent run, one FINISHED child per candidate (the ones
    result.json names), nothing RUNNING; candidates in ``kept`` (name -> run id, finished before a fault)
    were not trained again. An attempt a fault interrupted is KILLED, one it failed FAILED (with its error), beside
    the candidate's FINISHED run. Returns the parent run's id."""
    runs = stack.mlflow_runs(study)
    assert not [r for r in runs if r["status"] == "RUNNING"], runs
    parents = [r for r in runs if not r["parent"]]
    assert [p["status"] for p in parents] == ["FINISHED"], runs
    children = [r for r in runs if r["parent"]]
    assert {r["parent"] for r in children} == {parents[0]["id"]}, runs
    finished = {r["candidate"]: r["id"] for r in children if r["status"] == "FINISHED"}
    assert Counter(r["candidate"] for r in children if r["status"] == "FINISHED") == Counter(CANDIDATES), runs
    assert {r["status"] for r in children} <= {"FINISHED", "KILLED", "FAILED"}, runs  # attempts a fault ended
    result = json.loads((stack.out / study / "result.json").read_text())
    assert result["mlflow"]["parent_run_id"] == parents[0]["id"]
    assert {c["name"]: c["mlflow_run_id"] for c in result["candidates"]} == finished
    assert all(c["status"] == "finished" for c in result["candidates"])
    for name, run_id in (kept or {}).items():
        assert finished[name] == run_id, f"{name} was trained again"
    return parents[0]["id"]


def _prefect_whole(stack: Stack, run_id: str) -> None:
    """Prefect's record of the deployment run is whole too: it and every task run in it, or in its study subflow,
    ended Completed (a task run's state reaches the server as an event: one sent while the server was down is
    sent again once it is back, and the server records it when it has processed it: up to a minute here)."""
    deadline = time.monotonic() + 60.0
    while True:
        states = stack.sql(
            "SELECT t.name || '=' || t.state_type FROM task_run t JOIN flow_run f ON f.id = t.flow_run_id"
            f" WHERE f.id = '{run_id}' OR f.parent_task_run_id IN (SELECT id FROM task_run WHERE flow_run_id = '{run_id}')",
            db="prefect").split()
        whole = len(states) >= 2 + 2 * len(CANDIDATES) and all(s.endswith("=COMPLETED") for s in states)
        if whole or time.monotonic() > deadline:
            break
        time.sleep(2.0)
    assert len(states) >= 2 + 2 * len(CANDIDATES), states  # collect, open, train and assess each, record
    assert all(s.endswith("=COMPLETED") for s in states), states


def _finished_children(runs: list[dict]) -> dict[str, str]:
    return {r["candidate"]: r["id"] for r in runs if r["parent"] and r["status"] == "FINISHED"}


def _clear(stack: Stack, study: str, run_id: str, state) -> None:
    """The deployment run ended Completed with every task run Completed, or Failed with StudyIncomplete naming the
    candidates that failed, each with MLflow's error in result.json."""
    if state.type.value == "COMPLETED":
        _prefect_whole(stack, run_id)
        return
    assert state.type.value == "FAILED" and "StudyIncomplete" in state.message, f"{state}\n{stack.logs()}"
    result = json.loads((stack.out / study / "result.json").read_text())
    failed = [c for c in result["candidates"] if c["status"] != "finished"]
    assert failed and all(c["name"] in state.message and "Exception" in c["error"] for c in failed), result


def _completes(stack: Stack, study: str, state) -> dict[str, str]:
    """The study completes: it did by itself, or `rlformulate rerun` completes it. Returns the candidates that had
    finished when it ended (so must not be trained again)."""
    kept = _finished_children(stack.mlflow_runs(study))
    if state.type.value != "COMPLETED":
        done = stack.rerun(study)
        assert done.returncode == 0, f"{state}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}\n{stack.logs()}"
    return kept


def test_mlflow_killed_and_back_30_s_later(stack):
    """A call that finds the server gone waits for it (MLFLOW_HTTP_REQUEST_MAX_RETRIES / _BACKOFF_FACTOR on the
    worker), and the study completes. A request the kill cut off in flight is not sent again when the server may
    have processed it (MLflow's client does not repeat such a POST): that candidate fails, the study ends Failed
    with StudyIncomplete naming it (result.json written), and `rlformulate rerun` computes it."""
    run_id = stack.submit("fault-mlflow", seed=11)
    stack.when_training("fault-mlflow")
    stack.mlflow.kill()
    time.sleep(30)
    stack.mlflow.start()
    wait_http(f"{stack.tracking}/health", stack.mlflow.proc, stack.mlflow.log)
    state = stack.wait(run_id)
    _clear(stack, "fault-mlflow", run_id, state)
    _whole(stack, "fault-mlflow", _completes(stack, "fault-mlflow", state))


def test_prefect_server_restarts(stack):
    """The flow run's client waits for the server (PREFECT_CLIENT_MAX_RETRIES): the study completes."""
    run_id = stack.submit("fault-prefect", seed=12)
    stack.when_training("fault-prefect")
    stack.prefect.stop()
    stack.prefect.start()
    wait_http(f"{stack.api}/health", stack.prefect.proc, stack.prefect.log)
    state = stack.wait(run_id)
    assert state.type.value == "COMPLETED", f"{state}\n{stack.logs()}"
    _whole(stack, "fault-prefect", _completes(stack, "fault-prefect", state))
    _prefect_whole(stack, run_id)


def test_postgres_restarts(stack):
    """Both servers reconnect (their pools ping a connection before use); the clients retry what failed meanwhile,
    and the study completes. A write MLflow's client does not repeat (it may have been applied), cut off by the
    restart, fails its candidate instead: as when MLflow is killed, the study ends Failed and `rerun` completes it."""
    run_id = stack.submit("fault-postgres", seed=13)
    stack.when_training("fault-postgres")
    stack.cluster.restart()
    state = stack.wait(run_id)
    _clear(stack, "fault-postgres", run_id, state)
    _whole(stack, "fault-postgres", _completes(stack, "fault-postgres", state))


def test_worker_killed_mid_candidate(stack):
    """SIGKILL to the worker process while a candidate trains, and a new worker started. In our runs the flow run
    it had started ended with it, not Completed, and `rlformulate rerun` completes the study (a flow run that
    outlived its worker would complete by itself: ``_completes`` takes either)."""
    run_id = stack.submit("fault-worker", seed=14)
    stack.when_training("fault-worker")
    os.kill(stack.worker.proc.pid, signal.SIGKILL)
    stack.worker.proc.wait()
    stack.worker.start()
    state = stack.wait(run_id, timeout=300)
    _whole(stack, "fault-worker", _completes(stack, "fault-worker", state))
