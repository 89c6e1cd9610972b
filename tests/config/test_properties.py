"""Issue 18, item 8: property-based tests of the config loader (hypothesis).

Every input either loads or is rejected with a ``ConfigError`` (the CLI's exit code 2) whose
message names the source and what to fix; never another exception type (a traceback). Inputs:
arbitrary YAML structures, the shipped configs with one field mutated (wrong types, extreme and
non-finite values, deleted or unknown keys, empty and duplicated candidate lists), and ``--set``
overrides with arbitrary keys and values.
"""

from __future__ import annotations

import copy
import math
import os
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import event, given, settings
from hypothesis import strategies as st

from rlformulate.config.load import ConfigError, apply_overrides
from rlformulate.studies import load_config, parse_config, validate

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p for p in (ROOT / "configs").rglob("*.yaml"))
FUZZ = settings()  # the loaded profile (tests/conftest.py): "ci", fixed, or "fuzz", random

names = st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=12)
scalars = (st.none() | st.booleans() | st.integers(-(10**30), 10**30) | st.sampled_from([0, -1, 1, 2**63, -(2**63)])
           | st.floats(allow_nan=True, allow_infinity=True) | names)
structures = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                          | st.dictionaries(names, inner, max_size=4), max_leaves=12)


extremes = st.sampled_from([0, -1, 1, 2**31, 2**32 - 1, 2**32, 2**63, -(2**63), 10**30, 1e-300, -1e-300, 1e308,
                            -1e308, 0.0, -0.0, math.nan, math.inf, -math.inf, [], [0], [-1], {}, "", " "])


def _shipped(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def _paths(node, prefix=()):
    """Every path (tuple of keys and list indices) into a config mapping, the root excluded."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        yield (*prefix, key)
        yield from _paths(value, (*prefix, key))


SHIPPED_PATHS = {p: list(_paths(_shipped(p))) for p in SHIPPED}


def _rejected_well(exc: ConfigError, source: str) -> None:
    text = str(exc)
    assert not source or text.startswith(source) or text.startswith("dataset.") or "--set" in text, text
    assert "Traceback" not in text and len(text) < 4000 and text.strip(), text


def _usable(cfg) -> None:
    """What a loaded config promises the run: its seeds seed d3rlpy (numpy's legacy generator takes
    0..2**32-1), its networks have layers, its numbers are finite."""
    import numpy as np

    from rlformulate.config.sections import non_finite_path

    np.random.RandomState(cfg.seed)
    np.random.RandomState(cfg.ground_truth.seed)
    assert non_finite_path(cfg.model_dump(mode="python")) is None
    for fit in (getattr(cfg, "train", None), cfg.ope.fqe):
        if fit is not None:
            assert fit.hidden_units and min(fit.hidden_units) >= 1


def _load_or_reject(data, source: str = "config"):
    """``parse_config(data)`` and, when it loads, the promises of a loaded config; only ConfigError may come out."""
    try:
        cfg = parse_config(data, source)
    except ConfigError as exc:
        _rejected_well(exc, source)
        return None
    _usable(cfg)
    return cfg


@FUZZ
@given(structures)
def test_any_yaml_structure_loads_or_is_a_config_error(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "study.yaml"
        path.write_text(yaml.safe_dump(data, allow_unicode=True))
        try:
            cfg = load_config(path)
        except ConfigError as exc:
            _rejected_well(exc, str(path))
        else:
            _usable(cfg)


@FUZZ
@given(st.binary(max_size=200) | st.text(max_size=200))
def test_any_file_content_loads_or_is_a_config_error(content):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "study.yaml"
        path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8", "surrogatepass"))
        with pytest.raises(ConfigError) as info:
            load_config(path)  # no such text is a whole study config
        _rejected_well(info.value, str(path))


@st.composite
def mutated_configs(draw):
    """A shipped config with one path replaced, deleted, emptied, duplicated or given an unknown key."""
    source = draw(st.sampled_from(SHIPPED))
    data = copy.deepcopy(_shipped(source))
    path = draw(st.sampled_from(SHIPPED_PATHS[source]))
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    op = draw(st.sampled_from(["replace", "extreme", "delete", "unknown_key", "empty", "duplicate"]))
    if op == "replace":
        parent[last] = draw(structures)
    elif op == "extreme":
        parent[last] = draw(extremes)
    elif op == "delete":
        del parent[last]
    elif op == "unknown_key" and isinstance(parent[last], dict):
        parent[last][draw(names)] = draw(scalars)
    elif op == "empty":
        parent[last] = type(parent[last])() if isinstance(parent[last], list | dict | str) else None
    elif op == "duplicate" and isinstance(parent[last], list) and parent[last]:
        parent[last].append(copy.deepcopy(parent[last][0]))
    return source, path, op, data


@FUZZ
@given(mutated_configs())
def test_a_mutated_shipped_config_loads_or_is_a_config_error_naming_a_field(case):
    source, path, op, data = case
    try:
        cfg = parse_config(data, str(source))
    except ConfigError as exc:
        _rejected_well(exc, str(source))
        assert "invalid config" in str(exc), str(exc)
        event(f"rejected ({op})")
        return
    event(f"loaded ({op})")
    _usable(cfg)
    cwd = os.getcwd()
    os.chdir(ROOT)  # the shipped configs name their files relative to the repository root
    try:
        assert validate(cfg)  # what `rlformulate validate` checks before training: a summary, or ConfigError
    except ConfigError as exc:
        _rejected_well(exc, "")
    finally:
        os.chdir(cwd)


LISTED = [p for p in SHIPPED if isinstance(_shipped(p).get("candidates"), list)]  # not from_groups


@pytest.mark.parametrize("source", LISTED, ids=lambda p: p.relative_to(ROOT / "configs").as_posix())
def test_duplicate_and_empty_candidate_lists_are_rejected_naming_candidates(source):
    data = _shipped(source)
    for candidates in ([], [data["candidates"][0], copy.deepcopy(data["candidates"][0])]):
        with pytest.raises(ConfigError, match="candidates"):
            parse_config({**data, "candidates": candidates}, str(source))


override_keys = st.lists(names | st.sampled_from(["name", "seed", "gamma", "train", "n_steps", "ope", "fqe",
                                                   "candidates", "0", "9", "runtime", "dataset", "path"]),
                         min_size=0, max_size=4).map(".".join)


@FUZZ
@given(st.sampled_from(SHIPPED), st.lists(st.tuples(override_keys, st.text(max_size=20)), max_size=3),
       st.booleans())
def test_set_overrides_load_or_are_a_config_error(source, overrides, with_equals):
    data = _shipped(source)
    items = [f"{k}={v}" if with_equals else k for k, v in overrides]
    try:
        apply_overrides(data, items)
    except ConfigError as exc:
        assert "--set" in str(exc), str(exc)
        return
    _load_or_reject(data, str(source))


def test_non_finite_numbers_are_rejected_naming_the_field():
    data = _shipped(ROOT / "configs/lunarlander/state_space.quick.yaml")
    for path, value in ((("gamma",), math.nan), (("train", "learning_rate"), math.inf),
                        (("ope", "fqe", "learning_rate"), math.nan), (("ground_truth", "episodes"), math.inf)):
        mutated = copy.deepcopy(data)
        node = mutated
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
        with pytest.raises(ConfigError, match=".".join(path)):
            parse_config(mutated, "study.yaml")


def test_seeds_numpy_cannot_take_and_layerless_networks_are_rejected_naming_the_field():
    data = _shipped(ROOT / "configs/lunarlander/state_space.quick.yaml")
    for path, value in ((("seed",), -1), (("seed",), 2**32), (("ground_truth", "seed"), -5),
                        (("train", "hidden_units"), []), (("ope", "fqe", "hidden_units"), [64, 0])):
        mutated = copy.deepcopy(data)
        node = mutated
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
        with pytest.raises(ConfigError, match=".".join(path)):
            parse_config(mutated, "study.yaml")
    import d3rlpy

    d3rlpy.seed(2**32 - 1)  # the largest seed a config accepts is one d3rlpy takes
    assert parse_config({**data, "seed": 2**32 - 1}, "study.yaml").seed == 2**32 - 1


def test_a_config_file_that_is_not_utf8_is_a_config_error(tmp_path):
    path = tmp_path / "study.yaml"
    path.write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(ConfigError, match="not a text file in UTF-8"):
        load_config(path)


@settings(FUZZ, max_examples=max(50, settings().max_examples // 2))  # two CLI calls an input
@given(mutated_configs())
def test_a_rejected_config_exits_2_through_the_cli_and_writes_nothing(case):
    """``rlformulate validate`` and ``run`` on the mutated file: exit 2 with one message and no traceback,
    and ``run`` leaves no output directory (so no MLflow store or run) behind. Accepted ones are not run."""
    import contextlib
    import io

    from rlformulate.cli import main

    source, _, _, data = case
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        path, out = Path(tmp) / source.name, Path(tmp) / "outputs"
        path.write_text(yaml.safe_dump(data, allow_unicode=True))
        os.chdir(ROOT)  # the shipped configs name their files relative to the repository root
        try:
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(["validate", str(path)])
                if code == 2:
                    assert main(["run", str(path), "--output-dir", str(out)]) == 2
        finally:
            os.chdir(cwd)
        event(f"validate exit {code}")
        assert code in (0, 2) and "Traceback" not in err.getvalue()
        if code == 2:
            assert err.getvalue().startswith("rlformulate: ") and not out.exists()
