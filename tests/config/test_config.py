import subprocess
import sys
from pathlib import Path

import pytest

from rlformulate import ConfigError, load_config
from rlformulate.config import apply_overrides

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "configs/lunarlander/state_space.quick.yaml"


def test_shipped_configs_load():
    for path in sorted((ROOT / "configs").rglob("*.yaml")):
        cfg = load_config(path)
        assert cfg.candidates


def test_overrides_parse_yaml_values():
    cfg = load_config(QUICK, ["train.n_steps=3000", "train.learning_rate=1e-3", "candidates.0.name=S_x",
                              "ground_truth.enabled=false"])
    assert cfg.train.n_steps == 3000 and cfg.train.learning_rate == 1e-3
    assert cfg.candidates[0].name == "S_x" and cfg.ground_truth.enabled is False
    with pytest.raises(ConfigError, match="not a valid list index"):
        apply_overrides({"candidates": []}, ["candidates.3.name=x"])
    with pytest.raises(ConfigError, match="expected key.path=value"):
        apply_overrides({}, ["train.n_steps"])


@pytest.mark.parametrize(
    "override, expect",
    [
        ("train.n_stepz=5", "train.n_stepz: unknown key"),
        ("train.n_steps_per_epoch=999999", "n_steps_per_epoch must be <= n_steps"),
        ("kind=bandit", "kind: 'bandit' is not a study kind; expected one of ["),
        ("candidates.1.name=S_orig", "duplicate candidate name 'S_orig'"),
        ("dataset.collect.behavior.0.episodes=0", "dataset.collect.lunarlander.behavior.0.episodes"),
    ],
)
def test_bad_config_names_the_field(override, expect):
    with pytest.raises(ConfigError) as err:
        load_config(QUICK, [override])
    assert expect in str(err.value)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "rlformulate.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_cli_rejects_bad_config_with_exit_2_and_no_traceback(tmp_path):
    proc = _cli("run", str(QUICK), "--set", "candidates.2.features.0=altitude", "--output-dir", str(tmp_path / "o"),
                cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "candidates[2].features[0]" in proc.stderr and "'altitude'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()  # nothing half-written
    proc = _cli("validate", str(tmp_path / "missing.yaml"), cwd=tmp_path)
    assert proc.returncode == 2 and "config file not found" in proc.stderr


def test_cli_validate_ok(tmp_path):
    proc = _cli("validate", str(QUICK), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "noise_0" in proc.stdout and "3 candidates" in proc.stdout


def test_the_docs_config_reference_is_current():
    from rlformulate.studies.config_reference import markdown

    page = ROOT / "docs" / "reference" / "config.md"
    assert markdown() in page.read_text(), f"regenerate {page.relative_to(ROOT)}: python -m rlformulate.studies.config_reference"


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*/*.yaml")), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_a_saved_config_parses_again(path):
    """What ``rerun`` does: the config.json a study saved (every field set, defaults included) is a valid config."""
    import json

    from rlformulate.studies import load_config, parse_config

    cfg = load_config(path)
    saved = json.loads(json.dumps(cfg.model_dump(mode="json", by_alias=True)))
    assert parse_config(saved, f"saved {path.name}") == cfg


@pytest.mark.parametrize("model", ["CQLConfig", "FQEConfig"])
def test_cql_and_fqe_settings_pinned(model):
    """Every field's default, description and validation, as before the two models shared a base (issue 31)."""
    import json
    import math

    from pydantic import ValidationError

    from rlformulate.config import sections

    cls = getattr(sections, model)
    pinned = json.loads((ROOT / "tests/fixtures/fit_settings.schema.json").read_text())[model]
    assert cls.model_json_schema() == pinned  # defaults, descriptions, bounds, types, no extra keys
    assert cls().model_dump() == {k: v["default"] for k, v in pinned["properties"].items()}
    for bad in ({"n_steps": 0}, {"n_steps_per_epoch": 0}, {"learning_rate": 0.0}, {"learning_rate": math.nan},
                {"batch_size": 0}, {"target_update_interval": 0}, {"hidden_units": []}, {"hidden_units": [0]},
                {"trainer": "stock"}, {"compile": "sometimes"}, {"extra_key": 1},
                {"n_steps": 100, "n_steps_per_epoch": 101}, {"compile": True, "trainer": "d3rlpy"}):
        with pytest.raises(ValidationError):
            cls(**bad)
    assert cls(n_steps=1, n_steps_per_epoch=1, learning_rate=1e-9, batch_size=1, target_update_interval=1,
               hidden_units=[1], trainer="d3rlpy", compile=False).n_steps_per_epoch == 1
    assert cls(n_steps=30_000).compiled and not cls(n_steps=29_999).compiled and not cls(trainer="d3rlpy").compiled
    assert cls(n_steps=2_000, compile=True).compiled
