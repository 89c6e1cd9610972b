"""Issue 18, item 2: no name in a config leads a write outside the output directory.

Every name that becomes a path component has the study name's pattern (candidates may also hold
``+``, as the ``from_groups`` names do); a name that does not match is rejected with exit code 2
before anything is written. Every path a study writes under is checked after resolving it.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rlformulate import ConfigError, load_config
from rlformulate.files import contained
from tests.flows.tiny import QUICK, TINY

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs/lunarlander"
ESCAPES = ["../../../x", "a/b", "/tmp/x", "..", ".hidden", "a\\b", ""]


@pytest.mark.parametrize("name", ESCAPES)
@pytest.mark.parametrize("config, field", [
    ("state_space.quick.yaml", "candidates.0.name"),
    ("reward.quick.yaml", "rewards.0.name"),
    ("ope_quality.quick.yaml", "policies.0.name"),
    ("state_space.quick.yaml", "name"),
])
def test_a_name_that_is_not_a_path_component_is_rejected(config, field, name):
    with pytest.raises(ConfigError) as err:
        load_config(CONFIGS / config, [f"{field}={name!r}" if name else f"{field}=''"])
    assert f"{field}: String should match pattern" in str(err.value), str(err.value)


def test_a_trained_policy_reference_that_escapes_is_rejected():
    with pytest.raises(ConfigError) as err:
        load_config(CONFIGS / "reward.quick.yaml", ["good=train:../../x"])
    assert "good" in str(err.value)


def test_names_that_are_path_components_still_load():
    cfg = load_config(CONFIGS / "state_space.quick.yaml", ["candidates.0.name=task+physio_v1.2-a"])
    assert cfg.candidates[0].name == "task+physio_v1.2-a"


def test_cli_rejects_an_escaping_candidate_with_exit_2_and_writes_nothing(tmp_path):
    out = tmp_path / "outputs"
    sets = [a for s in TINY + ["candidates.0.name=../../../x"] for a in ("--set", s)]  # tiny, should it ever run
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(QUICK), *sets, "--output-dir", str(out)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "candidates.0.name: String should match pattern" in proc.stderr and "Traceback" not in proc.stderr
    assert os.listdir(tmp_path) == []  # no output directory, no d3rlpy_logs, nothing


def test_contained_refuses_paths_that_resolve_outside(tmp_path):
    root = tmp_path / "out"
    (root / "policies").mkdir(parents=True)
    assert contained(root, "policies", "S_orig-abc") == root / "policies" / "S_orig-abc"
    assert contained(root, "study") == root / "study"
    for parts in (("policies", "../../x"), ("..",), ("/etc/passwd",), ("policies", "../../out2/y")):
        with pytest.raises(ValueError, match="outside"):
            contained(root, *parts)
    (tmp_path / "elsewhere").mkdir()
    (root / "policies" / "link").symlink_to(tmp_path / "elsewhere")  # a link that leads out
    with pytest.raises(ValueError, match="outside"):
        contained(root, "policies", "link", "S_orig")
