"""The worked example of your own logs (configs/examples/own_logs.yaml) end to end through the CLI, on tiny budgets."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "configs/examples/own_logs.yaml"
TINY = ["train.n_steps=100", "train.n_steps_per_epoch=50", "train.hidden_units=[16]", "train.batch_size=32",
        "ope.fqe.n_steps=100", "ope.fqe.n_steps_per_epoch=50", "ope.fqe.hidden_units=[16]", "ope.fqe.batch_size=32",
        "ope.bootstrap.n_resamples=100", "runtime.task_runner=thread", "runtime.max_workers=2",
        "runtime.show_progress=false"]

pytestmark = pytest.mark.slow


def test_own_logs_example_runs_from_the_csv_to_the_ranked_groups(tmp_path, shared_api):
    out = tmp_path / "outputs"
    sets = [a for s in TINY for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(EXAMPLE.relative_to(ROOT)), *sets,
                           "--output-dir", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "own-logs/result.json").read_text())
    names = ["task", "physio", "wl", "task+physio", "task+wl", "physio+wl", "task+physio+wl", "random"]
    assert [c["name"] for c in result["candidates"]] == names
    assert all(c["status"] == "finished" for c in result["candidates"])
    assert sorted(result["ranking"]) == sorted(names) and result["selected"] == result["ranking"][0]
    assert f"selected: {result['selected']}" in proc.stdout
    by_name = {c["name"]: c for c in result["candidates"]}
    assert by_name["task+wl"]["features"] == ["sysmon_oldest_failure_s", "track_error_px", "resman_tanks_out",
                                              "comm_prompt_pending", "engaged_tracking", "wl_overall"]
    assert result["dataset"]["action_labels"] == {"comm": 0, "none": 1, "resman": 2, "sysmon": 3, "tracking": 4}
    assert result["dataset"]["n_episodes"] == 6
    # the file really is as a user's logger wrote it: labels, no r. prefix, no terminal column
    head = pd.read_csv(ROOT / "configs/examples/own_logs.csv", nrows=5)
    assert not pd.api.types.is_numeric_dtype(head["automation"]) and "terminal" not in head and not any(c.startswith("r.") for c in head)


def test_the_issue_s_config_runs_on_a_generated_file(tmp_path, shared_api):
    from tests.own_logs import sessions_frame, write_config

    config = write_config(tmp_path, sessions_frame(n_sessions=6, n_steps=12))
    sets = [a for s in TINY for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(config), *sets, "--output-dir",
                           str(tmp_path / "outputs")], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((tmp_path / "outputs/my-study/result.json").read_text())
    assert [c["name"] for c in result["candidates"]] == ["task", "physio", "task+physio"]
    assert result["selected"] in ("task", "physio", "task+physio")
    assert result["dataset"]["action_labels"] == {"auto": 0, "manual": 1, "off": 2}
