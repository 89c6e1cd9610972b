"""Issue 18, item 6: small correctness defects, each a test that failed before."""

from pathlib import Path

import pytest

from rlformulate.evaluation.selection import (
    rank,
    score,
    selection_metric,
    selection_rule,
)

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


def test_cohens_d_is_none_where_undefined_not_inf_or_zero():
    import math

    from rlformulate.studies.reward.separation import cohens_d, separation

    assert cohens_d([2.0, 2.0], [1.0, 1.0]) is None  # pooled sd 0: was +inf
    assert cohens_d([1.0, 1.0], [2.0, 2.0]) is None  # was -inf
    assert cohens_d([1.0, 1.0], [1.0, 1.0]) is None  # 0/0: was 0.0
    assert cohens_d([1.0], [2.0]) is None  # no degree of freedom: raised
    assert separation([1.0], [2.0], paired=True, n_resamples=10).cohens_d is None  # was 0.0
    assert separation([3.0, 3.0], [1.0, 1.0], paired=True, n_resamples=10).cohens_d is None
    assert cohens_d([2.0, 4.0, 6.0], [1.0, 2.0, 3.0]) == pytest.approx(2 / math.sqrt(2.5))  # defined: unchanged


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


def test_an_undefined_cohens_d_is_null_in_a_valid_result_and_ranked_last(tmp_path):
    import json

    import jsonschema

    from rlformulate.files import write_json_atomic
    from rlformulate.studies.reward.report import render_reward
    from rlformulate.studies.reward.results import (
        rank_by_separation,
        select_by_separation,
    )
    from rlformulate.studies.reward.separation import separation

    seps = {"flat": separation([2.0, 2.0, 2.0], [1.0, 1.0, 1.0], paired=True, n_resamples=20).to_dict(),
            "r1": separation([2.0, 3.0, 4.0], [1.0, 1.5, 1.0], paired=True, n_resamples=20).to_dict(),
            "r2": separation([2.0, 3.0, 4.0], [2.0, 2.5, 3.0], paired=True, n_resamples=20).to_dict()}
    entries = [{"name": n, "status": "finished", "reused": False, "mlflow_run_id": None, "error": None,
                "separation": s, "ope": {f"fqe_{r}": {"value": 1.0, "ci_low": 0.0, "ci_high": 2.0}
                                         for r in ("good", "bad")}} for n, s in seps.items()]
    assert rank_by_separation(entries, "cohens_d") == ["r1", "r2", "flat"]  # undefined last, not first (+inf)
    assert select_by_separation(entries, ["flat"], "cohens_d") is None  # an undefined value selects nothing
    result = {"study": "s", "kind": "reward", "candidates": entries, "ranking": ["r1", "r2", "flat"],
              "selected": "r1", "selection_rule": "argmax:cohens_d",
              "dataset": {"path": "x", "fingerprint": "sha256:" + "0" * 64, "n_transitions": 3, "n_episodes": 1},
              "mlflow": {"tracking_uri": "sqlite://", "experiment_id": "1", "parent_run_id": "p"}}
    back = json.loads(write_json_atomic(result, tmp_path / "result.json").read_text())
    assert back["candidates"][0]["separation"]["cohens_d"] is None
    jsonschema.validate(back, json.loads((ROOT / "tests/data/result.schema.json").read_text()))
    from rich.console import Console

    console = Console(record=True, width=200)
    render_reward(back, console)  # the report of a result read back from disk
    row = next(line for line in console.export_text().splitlines() if "Cohen's d" in line)
    assert "undefined" in row and "inf" not in row


def test_separation_is_told_whether_samples_are_paired_not_guessing_from_sizes():
    import numpy as np

    from rlformulate.studies.reward.separation import (
        bootstrap_mean_difference,
        separation,
    )

    values = np.random.default_rng(1).normal(size=40)
    with pytest.raises(TypeError):
        bootstrap_mean_difference(values, values)  # no default: the caller says
    with pytest.raises(TypeError):
        separation(values, values)
    paired = bootstrap_mean_difference(values, values.copy(), paired=True, n_resamples=300)
    assert (paired.ci_low, paired.ci_high) == (0.0, 0.0)
    # two independent samples that happen to have equal sizes: each resampled on its own
    unpaired = bootstrap_mean_difference(values, values.copy(), paired=False, n_resamples=300)
    assert unpaired.value == 0.0 and unpaired.ci_low < -0.1 and unpaired.ci_high > 0.1
    with pytest.raises(ValueError, match="paired samples need equal sizes"):
        bootstrap_mean_difference(values, values[:30], paired=True)
    assert bootstrap_mean_difference(values, values[:30], paired=False, n_resamples=50).ci_low < 0


def test_an_agent_that_uses_no_feature_has_undefined_utilization(tmp_path):
    import json
    import math

    import numpy as np
    from rich.console import Console

    from rlformulate.evaluation.utilization import state_utilization
    from rlformulate.files import write_json_atomic
    from rlformulate.studies.state_space.report import _render_utilization

    class ConstantQ:
        action_size = 2

        def predict_value(self, obs, actions):
            return np.ones(len(obs))

    obs = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    su = state_utilization(ConstantQ(), obs, ["a", "b", "c"], {"g1": ["a"], "g2": ["b", "c"]})
    assert all(math.isnan(v) for v in su["features"].values())  # was 1/3 each
    assert set(su["groups"]) == {"g1", "g2"} and all(math.isnan(v) for v in su["groups"].values())
    back = json.loads(write_json_atomic({"state_utilization": su}, tmp_path / "r.json").read_text())
    assert back["state_utilization"] == {"features": {"a": None, "b": None, "c": None},
                                         "groups": {"g1": None, "g2": None}}
    for groups in (su["groups"], back["state_utilization"]["groups"]):  # in memory (NaN) and read back (null)
        console = Console(record=True, width=120)
        _render_utilization([{"name": "flat", "state_utilization": {"groups": groups}},
                             {"name": "ok", "state_utilization": {"groups": {"g1": 0.25, "g2": 0.75}}}], console)
        text = console.export_text()
        assert "undefined" in text and "25.0%" in text and "nan" not in text
