"""The champion of a study on a user's file with labelled actions answers in the user's labels."""

import json
import subprocess
import sys
from pathlib import Path

import d3rlpy
import mlflow
import numpy as np
import pytest

from tests.flows.test_own_logs_example import ROOT, TINY
from tests.own_logs import FEATURES, LABELS, sessions_frame, write_config

pytestmark = pytest.mark.slow


def test_the_champion_s_pyfunc_returns_the_original_labels(tmp_path, monkeypatch, shared_api):
    frame = sessions_frame(n_sessions=6, n_steps=12)
    config = write_config(tmp_path, frame)
    out = tmp_path / "outputs"
    sets = [a for s in TINY for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(config), *sets, "--output-dir", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "my-study/result.json").read_text())
    winner = next(c for c in result["candidates"] if c["name"] == result["selected"])
    assert result["champion"]["model"] == "my-study-policy"
    spec = json.loads((Path(winner["policy_dir"]) / "policy.json").read_text())
    assert spec["action_labels"] == LABELS  # index i is LABELS[i]: sorted order

    uri = result["mlflow"]["tracking_uri"]
    client = mlflow.MlflowClient(uri)
    params = client.get_run(result["mlflow"]["parent_run_id"]).data.params
    assert json.loads(params["dataset.action_labels"]) == {"auto": 0, "manual": 1, "off": 2}

    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("MLFLOW_REGISTRY_URI", uri)
    champion = mlflow.pyfunc.load_model("models:/my-study-policy@champion")
    answered = np.asarray(champion.predict(frame))  # every column of the file: extra ones are ignored
    assert answered.shape == (len(frame),) and all(isinstance(a, str) for a in answered)
    # the same policy, read as d3rlpy saved it, gives the indices those labels stand for
    algo = d3rlpy.load_learnable(str(Path(winner["policy_dir"]) / "policy.d3"), device=None)
    x = frame[winner["features"]].to_numpy(dtype=np.float32)
    np.testing.assert_array_equal(answered, np.asarray(LABELS, dtype=object)[algo.predict(x)])
    assert set(winner["features"]) <= {c for cols in FEATURES.values() for c in cols}
