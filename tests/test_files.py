"""Issue 18, item 3: writes that cannot tear.

One helper writes every file (temporary file beside the target, fsync, replace, cleanup on
error, mode 0644); a policy directory is written beside its target and renamed into place.
"""

import json
import os
import re
from pathlib import Path

import d3rlpy
import pytest

from rlformulate.files import write_atomic, write_json_atomic
from rlformulate.formulation.spaces import StateSpace
from rlformulate.policies.wrappers import RandomPolicy, save_policy

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def usual_umask():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_a_json_record_is_readable_by_others_and_fsynced(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd))[1])
    path = write_json_atomic({"a": 1}, tmp_path / "run.json")
    assert json.loads(path.read_text()) == {"a": 1}
    assert path.stat().st_mode & 0o777 == 0o644  # mkstemp alone gives 0600
    assert synced, "the file was renamed into place without an fsync"
    assert os.listdir(tmp_path) == ["run.json"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary_file(tmp_path):
    path = write_json_atomic({"old": True}, tmp_path / "result.json")
    with pytest.raises(TypeError):
        write_json_atomic({"new": object()}, path)  # not JSON: fails after the temporary file exists
    assert json.loads(path.read_text()) == {"old": True}
    assert os.listdir(tmp_path) == ["result.json"]

    def half(fh):
        fh.write(b"half a tab")
        raise OSError("disk full")
    with pytest.raises(OSError, match="disk full"):
        write_atomic(tmp_path / "ope_table.csv", half)
    assert os.listdir(tmp_path) == ["result.json"]


def test_one_helper_writes_files():
    """No module keeps its own copy of the temporary-file-and-rename dance."""
    src = ROOT / "src/rlformulate"
    copies = [str(p.relative_to(ROOT)) for p in sorted(src.rglob("*.py"))
              if p.name != "files.py" and re.search(r"mkstemp|def _write_atomic", p.read_text())]
    assert copies == []
    quality = (src / "studies/ope_quality/results.py").read_text()
    assert 'open(path, "w"' not in quality and ".write_text(" not in quality  # the tables, in place


def _built_cql(obs_dim=3, actions=2):
    algo = d3rlpy.algos.DiscreteCQLConfig(encoder_factory=d3rlpy.models.VectorEncoderFactory([8])).create(device="cpu:0")
    algo.create_impl((obs_dim,), actions)
    return algo


class _TornSave:
    """An algorithm whose save writes part of its file and then fails (the disk fills, the process dies)."""

    def save(self, fname):
        Path(fname).write_bytes(b"torn")
        raise OSError("disk full")


def test_a_policy_directory_is_replaced_as_one_unit(tmp_path):
    space = StateSpace(name="S", base=("a", "b", "c"))
    out = tmp_path / "policies" / "S_orig-abc"
    save_policy(_built_cql(), space, 2, out)
    assert sorted(os.listdir(out)) == ["policy.d3", "policy.json"]
    assert out.stat().st_mode & 0o777 == 0o755 and (out / "policy.json").stat().st_mode & 0o777 == 0o644
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    with pytest.raises(OSError, match="disk full"):
        save_policy(_TornSave(), space, 2, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old policy, whole
    assert os.listdir(out.parent) == ["S_orig-abc"]  # no staging directory left beside it

    (out / "stray").write_text("from an older save")
    save_policy(RandomPolicy(2), space, 2, out)  # a new save replaces the directory, not file by file
    assert sorted(os.listdir(out)) == ["policy.json"]
    assert json.loads((out / "policy.json").read_text())["policy"] == "random"
    assert os.listdir(out.parent) == ["S_orig-abc"]


def test_json_records_hold_null_never_nan_or_infinity(tmp_path):
    import json

    import numpy as np

    from rlformulate.files import json_safe, write_json_atomic

    obj = {"a": float("nan"), "b": [float("inf"), -np.inf, np.float32(0.5), np.float64("nan")], "c": (1, "x"),
           "d": {"e": np.int64(3), "f": np.bool_(True), "g": None, "h": 1.5}}
    path = write_json_atomic(obj, tmp_path / "result.json")

    def refuse(constant):
        raise AssertionError(f"{constant} in JSON")

    back = json.loads(path.read_text(), parse_constant=refuse)  # a strict reader: NaN/Infinity refused
    assert back == {"a": None, "b": [None, None, 0.5, None], "c": [1, "x"], "d": {"e": 3, "f": True, "g": None, "h": 1.5}}
    assert json_safe(obj)["b"][2] == 0.5 and type(json_safe(obj)["d"]["e"]) is int
