"""Nothing real skips in CI: with ``CI=true`` a missing Chromium, PostgreSQL or mount namespace fails its test with a
message naming it; outside CI it skips, and the skip's reason names it (tests/components.py)."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests import components

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def bare_path(tmp_path, monkeypatch):
    """A PATH with no commands on it: no chromium, chromedriver, pg_config or unshare."""
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    return empty


@pytest.mark.parametrize("ci", ["true", "1", "TRUE"])
def test_in_ci_a_missing_chromium_fails_and_names_it(bare_path, monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.fail.Exception) as failed:
        components.chromium()
    assert "Chromium is missing" in str(failed.value) and "apt-get install chromium chromium-driver" in str(failed.value)
    assert "CI=true" in str(failed.value)


@pytest.mark.parametrize("ci", [None, "", "false", "0"])
def test_outside_ci_a_missing_chromium_skips_and_names_it(bare_path, monkeypatch, ci):
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.skip.Exception) as skipped:
        components.chromium()
    assert "Chromium is missing: chromium and chromedriver not on PATH" in str(skipped.value)


def test_a_missing_postgres_and_mount_namespace_fail_in_ci_and_skip_outside(bare_path, monkeypatch, tmp_path):
    nowhere = tmp_path / "no-postgresql"  # neither pg_config on PATH nor /usr/lib/postgresql/*/bin/initdb
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="PostgreSQL is missing: .*apt-get install postgresql"):
        components.postgres_bindir(nowhere)
    with pytest.raises(pytest.fail.Exception, match="A mount namespace is missing: unshare --mount"):
        components.mount_namespace()  # no unshare on PATH
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="PostgreSQL is missing"):
        components.postgres_bindir(nowhere)
    with pytest.raises(pytest.skip.Exception, match="A mount namespace is missing"):
        components.mount_namespace()


def test_a_found_postgres_is_its_newest_bin_directory(bare_path, tmp_path, monkeypatch):
    fake = tmp_path / "postgresql"
    for version in ("13", "15"):
        (fake / version / "bin").mkdir(parents=True)
        (fake / version / "bin" / "initdb").touch()
    monkeypatch.setattr(components.os, "geteuid", lambda: 1000)  # not root: no `postgres` user needed
    assert components.postgres_bindir(fake) == fake / "15" / "bin"


def test_the_browser_test_fails_in_ci_when_chromium_is_hidden_from_path(tmp_path):
    """The pytest outcome itself, in a subprocess whose PATH lacks chromium: failed under CI=true, skipped without."""
    test = tmp_path / "test_browser_check.py"
    test.write_text(textwrap.dedent("""
        from tests.components import chromium

        def test_needs_the_browser():
            chromium()  # what tests/flows/test_mlflow_ui.py calls first
    """))
    (tmp_path / "bin").mkdir()

    def pytest_run(ci: str | None):
        env = {"PATH": str(tmp_path / "bin"), "PYTHONPATH": str(ROOT), **({"CI": ci} if ci is not None else {})}
        return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rfEs", "-p", "no:cacheprovider", str(test)],
                              cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)

    in_ci = pytest_run("true")
    assert in_ci.returncode == 1, in_ci.stdout + in_ci.stderr
    assert "1 failed" in in_ci.stdout and "Chromium is missing" in in_ci.stdout, in_ci.stdout
    outside = pytest_run(None)
    assert outside.returncode == 0, outside.stdout + outside.stderr
    assert "1 skipped" in outside.stdout and "SKIPPED" in outside.stdout and "Chromium is missing" in outside.stdout
