"""Issue 18, item 1: every cache key holds a fingerprint of the package's own source.

After a code change (an estimator fix), a rerun must not reuse numbers the old code computed.
"""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import rlformulate.fingerprint as fingerprint
from rlformulate import load_config
from rlformulate.studies.ope_quality.plan import policy_key
from rlformulate.studies.reward.plan import reward_key
from rlformulate.studies.state_space.plan import candidate_key

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src/rlformulate"


def test_source_fingerprint_follows_every_module_and_is_computed_once(tmp_path):
    copy = tmp_path / "rlformulate"
    shutil.copytree(PACKAGE, copy, symlinks=False, ignore=shutil.ignore_patterns("__pycache__"))
    assert fingerprint.tree_fingerprint(copy) == fingerprint.source_fingerprint()  # flows/ and tasks/ links followed
    (copy / "__pycache__").mkdir(exist_ok=True)
    (copy / "__pycache__" / "x.py").write_text("ignored")
    assert fingerprint.tree_fingerprint(copy) == fingerprint.source_fingerprint()
    estimators = copy / "ope/estimators.py"
    estimators.write_text(estimators.read_text() + "\n# an estimator fix\n")
    assert fingerprint.tree_fingerprint(copy) != fingerprint.source_fingerprint()
    task = copy / "tasks/state_space.py"  # the Prefect side counts too
    task.write_text(task.read_text().replace("def ", "def  ", 1))
    assert fingerprint.tree_fingerprint(copy) != fingerprint.source_fingerprint()
    assert fingerprint.source_fingerprint.cache_info().misses <= 1  # functools.cache: once per process
    assert re.fullmatch(r"0\.1\.0\+src\.[0-9a-f]{16}", fingerprint.cache_version())


@pytest.fixture
def other_source(monkeypatch):
    """The same package after a code change: another source fingerprint."""
    def change():
        monkeypatch.setattr(fingerprint, "source_fingerprint", lambda: "0123456789abcdef")
    return change


def test_state_space_candidate_key_changes_with_the_source(other_source):
    cfg = load_config(ROOT / "configs/lunarlander/state_space.quick.yaml")
    before = candidate_key(cfg, "S_orig", "sha256:data", "sqlite:///x.db")
    assert candidate_key(cfg, "S_orig", "sha256:data", "sqlite:///x.db") == before
    other_source()
    assert candidate_key(cfg, "S_orig", "sha256:data", "sqlite:///x.db") != before


def test_reward_key_changes_with_the_source(other_source):
    cfg = load_config(ROOT / "configs/lunarlander/reward.quick.yaml")
    policies = {r: {"handle": {"reference": f"train:{r}", "fingerprint": "sha256:p"}} for r in ("good", "bad")}
    before = reward_key(cfg, "f", "sha256:data", policies)
    other_source()
    assert reward_key(cfg, "f", "sha256:data", policies) != before


def test_ope_quality_policy_key_changes_with_the_source(other_source):
    cfg = load_config(ROOT / "configs/lunarlander/ope_quality.quick.yaml")
    name = cfg.policies[0].name
    before = policy_key(cfg, name, "sha256:data", {"key": "mu"})
    other_source()
    assert policy_key(cfg, name, "sha256:data", {"key": "mu"}) != before


def test_no_key_holds_the_bare_version_string():
    """The trained-policy and behaviour-model keys (and any new one) go through ``cache_version()``."""
    offenders = [str(p.relative_to(ROOT)) for p in sorted(PACKAGE.rglob("*.py"))
                 if re.search(r"""["']version["']\s*:\s*__version__""", p.read_text())]
    assert offenders == []


def test_run_and_rerun_offer_no_reuse():
    for command in ("run", "rerun"):
        proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", command, "--help"], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 0 and "--no-reuse" in proc.stdout, proc.stdout + proc.stderr


def test_no_reuse_switches_saved_policies_off(monkeypatch):
    monkeypatch.delenv("RLFORMULATE_NO_REUSE", raising=False)
    assert fingerprint.reuse_saved()
    monkeypatch.setenv("RLFORMULATE_NO_REUSE", "1")
    assert not fingerprint.reuse_saved()
