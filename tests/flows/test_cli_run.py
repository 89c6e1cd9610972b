"""The command line end to end, as a user runs it: exit codes, the printed table, result.json."""

import json
import subprocess
import sys

import pytest

from tests.flows.tiny import QUICK, TINY

pytestmark = pytest.mark.slow


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "rlformulate.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_run_prints_ranked_table_and_report_reprints_it(tmp_path):
    sets = [a for s in TINY + ["name=cli-tiny", "runtime.show_progress=true"] for a in ("--set", s)]
    proc = run_cli("run", str(QUICK), *sets, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((tmp_path / "outputs/cli-tiny/result.json").read_text())
    out = proc.stdout
    for name in ("S_orig", "S_more", "S_less"):
        assert name in out
    assert f"selected: {result['selected']}" in out
    assert "ground-truth best (discounted return)" in out
    assert "registered: models:/cli-tiny-policy@champion (also @best-trained), version 1" in out
    assert (tmp_path / "outputs/mlflow.db").is_file()
    assert (tmp_path / "outputs/.prefect").is_dir()  # Prefect's home defaults under outputs/
    assert not (tmp_path / "d3rlpy_logs").exists()
    # candidates ran in 2 worker processes that shared the CLI's one local Prefect API
    assert "Starting temporary server" not in proc.stdout + proc.stderr
    assert result["config"]["runtime"]["task_runner"] == "process"
    assert "\r" not in proc.stdout + proc.stderr  # piped: log lines, no carriage-return progress bars

    rep = run_cli("report", str(tmp_path / "outputs/cli-tiny"), cwd=tmp_path)
    assert rep.returncode == 0 and f"selected: {result['selected']}" in rep.stdout
    missing = run_cli("report", str(tmp_path / "nowhere"), cwd=tmp_path)
    assert missing.returncode == 2 and "no result.json" in missing.stderr
