"""Issue 18, item 6: small correctness defects, each a test that failed before."""

from pathlib import Path

import pytest

from rlformulate.selection import rank, score, selection_metric, selection_rule

ROOT = Path(__file__).resolve().parents[1]


def _entry(name, value, low):
    return {"name": name, "status": "finished", "ope": {"fqe": {"value": value, "ci_low": low, "ci_high": value + 1}}}


def test_an_unknown_selection_rule_raises_instead_of_acting_as_argmax():
    entries = [_entry("A", 10.0, 0.0), _entry("B", 5.0, 4.0)]
    assert rank(entries, "fqe", "argmax") == ["A", "B"]
    assert rank(entries, "fqe", "lower_bound") == ["B", "A"]
    for call in (lambda: rank(entries, "fqe", "lowerbound"), lambda: score(entries[0], "fqe", "max"),
                 lambda: selection_metric("fqe", "median"), lambda: selection_rule("fqe", "")):
        with pytest.raises(ValueError, match="unknown selection rule"):
            call()
    with pytest.raises(ValueError, match="unknown selection rule"):
        rank([], "fqe", "lowerbound")  # even with nothing to rank


def test_runtime_swallows_no_exception_silently():
    lines = (ROOT / "flows/runtime.py").read_text().splitlines()
    silent = [i + 1 for i, line in enumerate(lines) if line.strip().startswith("except") and
              i + 1 < len(lines) and lines[i + 1].strip() == "pass"]
    assert silent == []


def test_the_scikit_learn_floor_has_what_the_behaviour_model_uses():
    """``ope/behavior.py`` uses ``sklearn.frozen`` (1.6) and ``CalibratedClassifierCV(method="temperature")`` (1.8)."""
    import tomllib

    from packaging.requirements import Requirement
    from packaging.version import Version

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = next(Requirement(d).specifier for d in deps if Requirement(d).name == "scikit-learn")
    assert not spec.contains(Version("1.7.2")) and spec.contains(Version("1.8.0"))
    source = (ROOT / "src/rlformulate/ope/behavior.py").read_text()
    assert "sklearn.frozen" in source and 'method="temperature"' in source  # what the floor is for
