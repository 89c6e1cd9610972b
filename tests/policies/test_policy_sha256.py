"""Issue 18, item 5: a policy file is a pickle, so it is loaded only when it is the file that was saved.

``save_policy`` records the sha256 of ``policy.d3`` in ``policy.json``; a ``study:`` or
``models:/`` policy directory whose file no longer matches is refused (exit code 2) before
``d3rlpy.load_learnable`` unpickles anything, and so is a file swapped after it was resolved.
"""

import dataclasses
import hashlib
import json
import pickle
import subprocess
import sys
from pathlib import Path

import d3rlpy
import pytest

from rlformulate import ConfigError
from rlformulate.formulation.spaces import StateSpace
from rlformulate.policies.references import handle_from_policy_dir, load_policy
from rlformulate.policies.wrappers import save_policy

ROOT = Path(__file__).resolve().parents[2]
FEATURES = ("x", "y", "vx", "vy", "angle", "angular_velocity", "left_leg", "right_leg")


class _Planted:
    """Unpickling this touches a file: what a planted pickle could do instead."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _saved_policy(policy_dir: Path) -> Path:
    algo = d3rlpy.algos.DiscreteCQLConfig(encoder_factory=d3rlpy.models.VectorEncoderFactory([8])).create(device="cpu:0")
    algo.create_impl((len(FEATURES),), 4)
    return save_policy(algo, StateSpace(name="S_orig", base=FEATURES), 4, policy_dir)


def test_the_sha256_is_recorded_at_save_and_a_match_loads(tmp_path):
    out = _saved_policy(tmp_path / "S_orig")
    meta = json.loads((out / "policy.json").read_text())
    assert meta["sha256"] == "sha256:" + hashlib.sha256((out / "policy.d3").read_bytes()).hexdigest()
    handle = handle_from_policy_dir("study:x/S_orig", "study", out, 4)
    assert handle.fingerprint == meta["sha256"]
    assert load_policy(handle).impl.action_size == 4


def test_a_changed_policy_file_is_refused_before_it_is_unpickled(tmp_path):
    out = _saved_policy(tmp_path / "S_orig")
    marker = tmp_path / "unpickled"
    (out / "policy.d3").write_bytes(pickle.dumps(_Planted(marker)))
    with pytest.raises(ConfigError, match=r"has sha256:[0-9a-f]{64}, but sha256:[0-9a-f]{64} was recorded"):
        handle_from_policy_dir("study:x/S_orig", "study", out, 4)
    assert not marker.exists()


def test_a_policy_without_a_recorded_sha256_is_refused(tmp_path):
    out = _saved_policy(tmp_path / "S_orig")
    meta = json.loads((out / "policy.json").read_text())
    del meta["sha256"]
    (out / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="records no sha256"):
        handle_from_policy_dir("models:/p@champion", "models", out, 4)


def test_a_file_swapped_after_it_was_resolved_is_not_loaded(tmp_path):
    out = _saved_policy(tmp_path / "S_orig")
    handle = handle_from_policy_dir("study:x/S_orig", "study", out, 4)
    marker = tmp_path / "unpickled"
    Path(handle.path).write_bytes(pickle.dumps(_Planted(marker)))
    with pytest.raises(ConfigError, match="was resolved as sha256:"):
        load_policy(handle)
    assert not marker.exists()
    assert dataclasses.replace(handle, path=None).path is None  # random handles have nothing to check


def test_the_cli_exits_2_on_a_changed_study_policy(tmp_path):
    study = tmp_path / "other-study"
    out = _saved_policy(study / "policies" / "S_orig")
    (study / "result.json").write_text(json.dumps({"study": "other-study", "candidates": [
        {"name": "S_orig", "status": "finished", "policy_dir": str(out)}]}))
    config = ROOT / "configs/lunarlander/reward.quick.yaml"

    def validate():
        return subprocess.run([sys.executable, "-m", "rlformulate.cli", "validate", str(config),
                               "--set", f"good=study:{study}/S_orig"], capture_output=True, text=True, timeout=300,
                              cwd=tmp_path)
    ok = validate()
    assert ok.returncode == 0, ok.stdout + ok.stderr
    (out / "policy.d3").write_bytes((out / "policy.d3").read_bytes() + b"\0")
    proc = validate()
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "good: policy reference" in proc.stderr and "was recorded when it was saved" in proc.stderr
    assert "Traceback" not in proc.stderr


def _registered(tmp_path, policy_dir):
    """``policy_dir`` registered as ``p-policy@champion`` in a fresh store; returns the store's URI."""
    from rlformulate import tracking

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    exp = tracking.get_or_create_experiment(uri, "p", artifact_location=(tmp_path / "mlartifacts").as_uri())
    run = tracking.start_run(uri, exp, "p/S_orig/0", {})
    tracking.register_policy(uri, run, policy_dir, "p-policy")
    return uri


def test_the_champion_pyfunc_checks_the_sha256_before_it_unpickles(tmp_path, monkeypatch):
    import mlflow
    import numpy as np
    import pandas as pd

    from rlformulate.tracking.registry import PolicyFileChanged

    uri = _registered(tmp_path, _saved_policy(tmp_path / "S_orig"))
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    model = mlflow.pyfunc.load_model("models:/p-policy@champion")  # the file that was saved: loads
    assert model.predict(pd.DataFrame(np.zeros((3, len(FEATURES))), columns=list(FEATURES))).shape == (3,)
    # the artifact store's copy is replaced by a planted pickle
    (stored,) = (tmp_path / "mlartifacts").rglob("policy.d3")
    marker = tmp_path / "unpickled"
    stored.write_bytes(pickle.dumps(_Planted(marker)))
    with pytest.raises(PolicyFileChanged, match=r"has sha256:[0-9a-f]{64}, but sha256:[0-9a-f]{64} was recorded"):
        mlflow.pyfunc.load_model("models:/p-policy@champion")
    assert not marker.exists()


def test_a_policy_directory_without_its_sha256_is_not_registered(tmp_path):
    from rlformulate.tracking.registry import PolicyFileChanged

    out = _saved_policy(tmp_path / "S_orig")
    meta = json.loads((out / "policy.json").read_text())
    del meta["sha256"]
    (out / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyFileChanged, match="records no sha256"):
        _registered(tmp_path, out)
