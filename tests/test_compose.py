"""docker-compose.yml and the Dockerfile, checked without a Docker engine.

- the compose file against the Compose Specification's JSON schema (tests/fixtures/compose-spec.json);
- the stack's shape: services, health checks, volumes, loopback-only ports, no secret in git;
- every command a project-image service runs exists, with the options it is given, in the package
  as the Dockerfile installs it (tests/flows/test_stack.py runs those same commands on loopback);
- the Dockerfile installs as the README's `make install` does: torch 2.13.0 first, then the package.
"""

import json
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from tests.flows.stack import compose, service_command

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((ROOT / "tests/fixtures/compose-spec.json").read_text())
BIN = Path(sys.executable).parent


def test_compose_file_is_valid_by_the_compose_specification():
    jsonschema.validate(compose(), SCHEMA)
    broken = compose()
    broken["services"]["worker"]["comand"] = ["typo"]  # the schema catches a misspelt key
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, SCHEMA)


def test_stack_services_health_checks_volumes_and_profiles():
    services = compose()["services"]
    assert {"postgres", "prefect-server", "mlflow", "worker", "dask-scheduler", "dask-worker"} == set(services)
    pg = services["postgres"]
    assert pg["healthcheck"]["test"] and any(v.startswith("postgres-data:") for v in pg["volumes"])
    assert "@${POSTGRES_HOST:-postgres}" in services["prefect-server"]["environment"]["PREFECT_SERVER_DATABASE_CONNECTION_URL"]
    ml = service_command("mlflow", {"POSTGRES_PASSWORD": "x"})
    assert ml[ml.index("--backend-store-uri") + 1].startswith("postgresql://") and "--serve-artifacts" in ml
    assert "mlflow:5000" in ml[ml.index("--allowed-hosts") + 1]
    assert any(v.startswith("mlflow-artifacts:") for v in services["mlflow"]["volumes"])
    for name in ("prefect-server", "mlflow"):
        assert services[name]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert services["worker"]["build"]["dockerfile"] == "Dockerfile"
    assert service_command("worker", {})[:3] == ["prefect", "worker", "start"]
    assert services["dask-scheduler"]["profiles"] == ["dask"] == services["dask-worker"]["profiles"]
    assert services["dask-worker"]["deploy"]["replicas"] == 2


def test_ports_are_loopback_only_and_no_secret_is_in_git():
    text = (ROOT / "docker-compose.yml").read_text()
    for name, svc in compose()["services"].items():
        for port in svc.get("ports", []):
            assert str(port).startswith("127.0.0.1:"), f"{name}: {port}"
    secrets = [(n, k, v) for n, svc in compose()["services"].items() for k, v in (svc.get("environment") or {}).items()
               if any(w in k for w in ("PASSWORD", "SECRET", "AUTH_STRING"))]
    # from .env only, each a variable without a default: compose refuses to start without it
    assert {k for _, k, _ in secrets} >= {"POSTGRES_PASSWORD", "MLFLOW_AUTH_ADMIN_PASSWORD", "MLFLOW_TRACKING_PASSWORD",
                                          "MLFLOW_FLASK_SERVER_SECRET_KEY", "PREFECT_SERVER_API_AUTH_STRING",
                                          "PREFECT_API_AUTH_STRING"}
    assert all(re.fullmatch(r"\$\{[A-Z_]+:\?[^}]*\}", str(v)) for _, _, v in secrets), secrets
    assert all("${POSTGRES_PASSWORD}" in str(v) for n, svc in compose()["services"].items()
               for k, v in (svc.get("environment") or {}).items() if "CONNECTION_URL" in k)
    required = set(re.findall(r"\$\{([A-Z_]+):\?", text))
    example = dict(line.split("=", 1) for line in (ROOT / ".env.example").read_text().splitlines()
                   if line and not line.startswith("#"))
    assert required <= set(example)
    assert ".env" in (ROOT / ".gitignore").read_text().split() and ".env" in (ROOT / ".dockerignore").read_text().split()
    tracked = subprocess.run(["git", "ls-files", ".env"], cwd=ROOT, capture_output=True, text=True).stdout
    assert tracked == ""


def test_both_servers_ask_for_the_credentials_every_client_sends():
    services = compose()["services"]
    ml = service_command("mlflow", {"POSTGRES_PASSWORD": "x"})
    assert ml[ml.index("--app-name") + 1] == "basic-auth"
    assert services["prefect-server"]["environment"]["PREFECT_SERVER_API_AUTH_STRING"].startswith(
        "${PREFECT_API_AUTH_STRING:?")
    admin = services["mlflow"]["environment"]
    for client in ("worker", "dask-worker"):
        env = services[client]["environment"]
        server = services["prefect-server"]["environment"]
        assert env["PREFECT_API_AUTH_STRING"] == server["PREFECT_SERVER_API_AUTH_STRING"]
        assert env["MLFLOW_TRACKING_USERNAME"] == admin["MLFLOW_AUTH_ADMIN_USERNAME"]
        assert env["MLFLOW_TRACKING_PASSWORD"] == admin["MLFLOW_AUTH_ADMIN_PASSWORD"]
    assert any(v.startswith("mlflow-auth:") for v in services["mlflow"]["volumes"])  # the user store survives restarts
    tomllib_extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert "mlflow[auth]==3.18.0" in tomllib_extras["auth"] and "mlflow[auth]==3.18.0" in tomllib_extras["test"]


def _project_image_services():
    return [n for n, s in compose()["services"].items() if s.get("image") == "rlformulate:latest"]


@pytest.mark.parametrize("name", ["prefect-server", "mlflow", "worker", "dask-scheduler", "dask-worker"])
def test_every_service_command_is_installed_with_its_options(name):
    assert name in _project_image_services()
    env = {"POSTGRES_PASSWORD": "x"}
    cmd = service_command(name, env)
    exe = BIN / cmd[0]
    assert exe.exists(), f"{cmd[0]}: not installed by the package (see the Dockerfile's pip install)"
    words = [w for w in cmd[1:] if not w.startswith("-")][:2 if cmd[0] == "prefect" else 1]
    helped = subprocess.run([str(exe), *words, "--help"], capture_output=True, text=True, timeout=120)
    assert helped.returncode == 0, helped.stderr[-2000:]
    for option in (w.split("=")[0] for w in cmd if w.startswith("--")):
        assert option in helped.stdout, f"{name}: `{' '.join([cmd[0], *words])}` has no option {option}"


def test_dockerfile_installs_as_the_readme_does():
    docker = (ROOT / "Dockerfile").read_text()
    runs = [shlex.split(line.removeprefix("RUN ")) for line in docker.splitlines() if line.startswith("RUN pip")]
    torch_pin = re.search(r"torch==([\d.]+)", (ROOT / "Makefile").read_text()).group(1)
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert f"torch=={torch_pin}" in project["dependencies"]
    assert runs[0][:3] == ["pip", "install", f"torch=={torch_pin}"]  # torch first, the README's pin
    package = next(r for r in runs if any(a.startswith(".") for a in r[2:]))
    extras = re.match(r"\.\[(.*)\]", next(a for a in package if a.startswith("."))).group(1).split(",")
    assert set(extras) <= set(project["optional-dependencies"]) and "dask" in extras  # the dask profile's commands
    assert "auth" in extras  # mlflow server --app-name basic-auth
    assert runs.index(package) > 0
    for path in ("src", "flows", "tasks", "configs", "prefect.yaml", "pyproject.toml"):
        assert re.search(rf"^COPY {re.escape(path)}\b", docker, re.M), f"the image lacks {path}"
