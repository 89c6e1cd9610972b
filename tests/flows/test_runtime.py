"""Flows' runtime (task runners, the shared local API), read as source."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_runtime_swallows_no_exception_silently():
    lines = (ROOT / "flows/runtime.py").read_text().splitlines()
    silent = [i + 1 for i, line in enumerate(lines) if line.strip().startswith("except") and
              i + 1 < len(lines) and lines[i + 1].strip() == "pass"]
    assert silent == []
