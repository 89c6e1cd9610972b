"""``rlformulate serve``: a study's deployment with a schedule, served by this process through Prefect's ``serve``.

The deployment runs ``flows/scheduled.py:scheduled_study`` with the config path, overrides,
output directory and tracking URI as its parameters, one run at a time: a run that falls due
while the last one still runs waits for it, so two runs never write the same study at once. Schedules need a real Prefect server (the
ephemeral API has no scheduler): the one in ``PREFECT_API_URL``, or a ``prefect server start``
on 127.0.0.1 that this process starts, with its database under ``$PREFECT_HOME``, and stops.
Ctrl-C and SIGTERM stop the runner (running flow runs are cancelled, their MLflow runs end
KILLED) and pause the deployment's schedule.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from prefect.client.schemas.schedules import CronSchedule
from prefect.settings import PREFECT_API_URL, temporary_settings
from prefect.types.entrypoint import EntrypointType

from rlformulate.config.load import ConfigError
from rlformulate.flows.scheduled import scheduled_study

SERVER_START_TIMEOUT_S = 180


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _healthy(api_url: str) -> bool:
    try:
        with urllib.request.urlopen(f"{api_url}/health", timeout=2) as response:
            return response.status == 200
    except OSError:
        return False


@contextmanager
def prefect_server(log_path: Path) -> Iterator[str]:
    """The Prefect API to serve on: ``$PREFECT_API_URL``, else a ``prefect server start`` on 127.0.0.1."""
    if os.environ.get("PREFECT_API_URL"):
        yield os.environ["PREFECT_API_URL"]
        return
    port = _free_port()
    api_url = f"http://127.0.0.1:{port}/api"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab") as log:
        server = subprocess.Popen([sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1",
                                   "--port", str(port), "--no-ui", "--analytics-off"],
                                  stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + SERVER_START_TIMEOUT_S
        while not _healthy(api_url):
            if server.poll() is not None:
                raise RuntimeError(f"prefect server exited with code {server.returncode}; see {log_path}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"prefect server did not answer on {api_url} within {SERVER_START_TIMEOUT_S} s; "
                                   f"see {log_path}")
            time.sleep(0.5)
        os.environ["PREFECT_API_URL"] = api_url  # for the flow-run processes the runner starts
        with temporary_settings(updates={PREFECT_API_URL: api_url}):  # this process read its settings at import
            yield api_url
    finally:
        os.environ.pop("PREFECT_API_URL", None)
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()


def serve_study(config: Path, overrides: list[str], output_dir: Path, tracking_uri: str | None, name: str,
                cron: str | None = None, interval: float | None = None) -> int:
    """Serve the study's deployment until Ctrl-C or SIGTERM; returns the exit code (0 on a clean stop)."""

    def interrupt(signum, frame=None):  # until Prefect's runner installs its own SIGTERM handler
        raise KeyboardInterrupt

    if cron is not None:
        try:
            CronSchedule(cron=cron)
        except ValueError as exc:  # pydantic's ValidationError: its first message says what is wrong
            reason = exc.errors()[0]["msg"].removeprefix("Value error, ") if hasattr(exc, "errors") else str(exc)
            raise ConfigError(f"--cron {cron!r}: not a valid cron schedule ({reason})") from None
    signal.signal(signal.SIGTERM, interrupt)
    parameters = {"config": str(config.resolve()), "overrides": list(overrides), "output_dir": str(output_dir),
                  "tracking_uri": tracking_uri}
    try:
        with prefect_server(output_dir / ".prefect" / "server.log") as api_url:
            when = f"cron {cron!r}" if cron else f"every {interval:g} s" if interval else "no schedule"
            print(f"rlformulate: serving deployment 'scheduled-study/{name}' ({when}) on {api_url}; "
                  f"Ctrl-C or SIGTERM stops it", flush=True)
            scheduled_study.serve(name=name, cron=cron, interval=interval, parameters=parameters,
                                  tags=["rlformulate"], limit=1, pause_on_shutdown=True,
                                  print_starting_message=False, entrypoint_type=EntrypointType.MODULE_PATH)
    except (KeyboardInterrupt, SystemExit):  # Ctrl-C, or SIGTERM before the runner started
        pass
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    print("rlformulate: serve stopped", flush=True)
    return 0
