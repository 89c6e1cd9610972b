"""Issue 18, item 4: each execution keeps its own record; ``run.json`` points at the latest.

Two executions of one study at once must not merge into each other's ``run.json`` or overwrite
each other's ``result.json``; a running execution of another live process is not resumed.
"""

import json
import os
import socket
import subprocess
import sys
import threading

from rlformulate import tracking
from rlformulate.files import replace_dir, staging_dir
from rlformulate.runs.execution import resumable_parent
from rlformulate.runs.record import load_record, update_record


def test_two_executions_keep_their_own_records(tmp_path):
    study = tmp_path / "s"
    update_record(study, parent_run_id="p1", status="running", config={"seed": 1}, only_p1=True)
    update_record(study, parent_run_id="p2", status="running", config={"seed": 2})
    update_record(study, parent_run_id="p1", status="complete")
    p1, p2 = load_record(study, "p1"), load_record(study, "p2")
    assert p1["status"] == "complete" and p1["config"] == {"seed": 1} and p1["only_p1"]
    assert p2["status"] == "running" and p2["config"] == {"seed": 2} and "only_p1" not in p2  # nothing mixed
    latest = load_record(study)
    assert latest == p1 and latest["execution"] == "executions/p1"
    assert json.loads((study / "executions/p2/run.json").read_text()) == p2


def test_a_record_update_without_a_parent_goes_to_the_latest_execution(tmp_path):
    study = tmp_path / "s"
    update_record(study, parent_run_id="p1", status="running")
    update_record(study, status="interrupted")
    assert load_record(study, "p1")["status"] == "interrupted"


def _record(study, uri, parent, pid):
    study.mkdir(parents=True, exist_ok=True)
    update_record(study, parent_run_id=parent, status="running", tracking_uri=uri, pid=pid, host=socket.gethostname())


def test_a_running_execution_of_a_live_process_is_not_resumed(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    parent = tracking.start_run(uri, tracking.get_or_create_experiment(uri, "s"), run_name="s/run", tags={})
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _record(tmp_path / "s", uri, parent, live.pid)
        assert resumable_parent(tmp_path / "s", uri) is None  # it is running now: this one gets a new parent
    finally:
        live.kill()
        live.wait()
    assert resumable_parent(tmp_path / "s", uri) == parent  # it died: resumed, as after a crash
    _record(tmp_path / "t", uri, parent, os.getpid())
    assert resumable_parent(tmp_path / "t", uri) == parent  # this process's own execution


def test_policy_directories_replaced_by_many_writers_at_once_stay_whole(tmp_path):
    target = tmp_path / "policies" / "S_orig-abc"
    errors = []

    def write(i):
        try:
            for _ in range(20):
                staged = staging_dir(target)
                (staged / "policy.d3").write_text(str(i))
                (staged / "policy.json").write_text(str(i))
                replace_dir(staged, target)
        except Exception as exc:  # noqa: BLE001 - collected and asserted below
            errors.append(exc)
    threads = [threading.Thread(target=write, args=(i,)) for i in range(4)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert errors == []
    assert os.listdir(target.parent) == ["S_orig-abc"]
    assert (target / "policy.d3").read_text() == (target / "policy.json").read_text()
