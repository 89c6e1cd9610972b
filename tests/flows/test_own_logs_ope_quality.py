"""``kind: ope_quality`` on a user's file, with the policies' true values given (``truth``) instead of rollouts."""

import json
import subprocess
import sys

import jsonschema
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from tests.data.test_user_file_rejected import run_rejected
from tests.flows.test_ope_quality_flow import SCHEMA
from tests.flows.test_own_logs_example import ROOT, TINY
from tests.own_logs import sessions_frame, write_kind_config

POLICIES = [{"name": "random", "reference": "random"}, {"name": "cql_half", "train": {"data_fraction": 0.5}},
            {"name": "cql_full", "train": {}}]
TRUTH = {"random": -0.5, "cql_half": 0.25, "cql_full": 0.75}


def _truth_file(tmp_path, frame=None, name="truth.csv"):
    frame = pd.DataFrame({"policy": list(TRUTH), "value": list(TRUTH.values())}) if frame is None else frame
    frame.to_parquet(tmp_path / name) if name.endswith(".parquet") else frame.to_csv(tmp_path / name, index=False)
    return str(tmp_path / name)


@pytest.mark.slow
@pytest.mark.parametrize("form", ["file", "values"])
def test_estimators_are_graded_against_the_given_values(tmp_path, form, shared_api):
    truth = {"file": _truth_file(tmp_path, name="truth.parquet"), "value_column": "value"} if form == "file" \
        else {"values": TRUTH}
    config = write_kind_config(tmp_path, sessions_frame(n_sessions=6, n_steps=12), "ope_quality", policies=POLICIES,
                               truth=truth, ope={"estimators": ["dm", "is", "wis"]})
    out = tmp_path / "outputs"
    sets = [a for s in TINY for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(config), *sets, "--output-dir", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "my-ope-quality/result.json").read_text())
    jsonschema.validate(result, SCHEMA)
    by = {c["name"]: c for c in result["candidates"]}
    assert all(c["status"] == "finished" and c["ground_truth"] is None for c in by.values())  # nothing rolled out
    source = "truth.values" if form == "values" else f"{truth['file']}:value"
    assert {n: c["given_truth"] for n, c in by.items()} == {n: {"discounted_mean": v, "source": source}
                                                            for n, v in TRUTH.items()}
    assert result["ground_truth_ranking"] == ["cql_full", "cql_half", "random"]
    assert result["ground_truth_selected"] == "cql_full"
    truth = np.array(list(TRUTH.values()))
    for est in ("dm", "is", "wis"):
        q, values = result["quality"][est], np.array([by[n]["ope"][est]["value"] for n in TRUTH])
        assert q["against"] == "given_truth.discounted_mean" and q["n_policies"] == 3
        assert q["spearman"] == pytest.approx(stats.spearmanr(values, truth).statistic)
        assert q["kendall"] == pytest.approx(stats.kendalltau(values, truth).statistic)
        assert q["regret_at_1"] == pytest.approx(truth.max() - truth[int(np.argmax(values))])
        assert q["mean_abs_error"] == pytest.approx(np.abs(values - truth).mean())
    regret = 0.75 - TRUTH[result["selected"]]
    assert result["verdict"]["regret"]["value"] == pytest.approx(regret)
    assert result["verdict"]["verdict"] == ("matches" if regret == 0 else "does not match")
    assert "truth (given)" in proc.stdout and "GT undiscounted" not in proc.stdout
    assert "estimator quality against the given truth" in proc.stdout


CASES = {
    "rollouts as well": (lambda tmp: {"file": _truth_file(tmp)}, {"ground_truth": {"enabled": True}},
                         "the policies' values are given, so there is nothing to roll out; set ground_truth.enabled: false"),
    "neither form": (lambda tmp: {"policy_column": "policy"}, {}, "truth: give exactly one of `values` or `file`"),
    "unknown policy": (lambda tmp: {"values": {**TRUTH, "cql_ful": 1.0}}, {},
                       "truth.values: ['cql_ful'] are not policies of the study"),
    "one value": (lambda tmp: {"values": {"random": 1.0}}, {},
                  "truth.values: only ['random'] of the policies ['random', 'cql_half', 'cql_full'] have a true value"),
    "missing file": (lambda tmp: {"file": str(tmp / "nope.csv")}, {}, "nope.csv does not exist"),
    "missing column": (lambda tmp: {"file": _truth_file(tmp), "value_column": "return"}, {},
                       "truth.csv has no column 'return' (truth.value_column); its columns are ['policy', 'value']"),
    "non-finite value": (lambda tmp: {"file": _truth_file(tmp, pd.DataFrame({"policy": list(TRUTH),
                                                                              "value": [1.0, "high", 2.0]}))}, {},
                         "column 'value': 1 value(s) are not finite numbers (empty, text, NaN or inf), first for "
                         "policy 'cql_half' (row 1): 'high'"),
    "policy twice": (lambda tmp: {"file": _truth_file(tmp, pd.DataFrame({"policy": ["random", "random", "cql_full"],
                                                                          "value": [1.0, 2.0, 3.0]}))}, {},
                     "policy 'random' has more than one row (rows [0, 1])"),
    "unknown policy in the file": (
        lambda tmp: {"file": _truth_file(tmp, pd.DataFrame({"policy": ["random", "cql_haf"], "value": [1.0, 2.0]}))},
        {}, "truth.file: ['cql_haf'] (column 'policy' of"),
    "empty file": (lambda tmp: {"file": _truth_file(tmp, pd.DataFrame({"policy": [], "value": []}))}, {},
                   "truth.csv has no rows; it needs one row per policy"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_truth_is_rejected_before_training(tmp_path, monkeypatch, capsys, case):
    truth, extra, expect = CASES[case]
    config = write_kind_config(tmp_path, sessions_frame(), "ope_quality", policies=POLICIES, truth=truth(tmp_path),
                               **extra)
    assert expect in run_rejected(tmp_path, monkeypatch, capsys, config)
