"""Running a study from Python through the public API, as docs/reference/api/index.md ("From Python") shows."""

import json

import pytest

import rlformulate
from tests.flows.tiny import QUICK, TINY

pytestmark = pytest.mark.slow


def test_run_study_from_a_path_returns_the_written_result(tmp_path, monkeypatch, prefect_api, capsys):
    monkeypatch.chdir(tmp_path)
    cfg = rlformulate.load_config(QUICK, TINY + ["name=api-tiny", "runtime.task_runner=thread"])
    assert "3 candidates" in rlformulate.validate_config(cfg)
    result = rlformulate.run_study(cfg, output_dir=tmp_path / "out")
    assert result == json.loads((tmp_path / "out/api-tiny/result.json").read_text())
    assert result["mlflow"]["tracking_uri"] == f"sqlite:///{tmp_path / 'out/mlflow.db'}"
    assert [c["status"] for c in result["candidates"]] == ["finished"] * 3
    rlformulate.render(result)
    assert f"selected: {result['selected']}" in capsys.readouterr().out
