"""The online study (issue 19.2-19.6): analysis with hand-computed answers, assignment, blocks, config errors, CLI."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import mannwhitneyu

from rlformulate import ConfigError, load_config
from rlformulate.cli import main
from rlformulate.studies.online_eval import (
    analyze,
    assign_agents,
    block_schedule,
    mann_whitney,
    plan_sessions,
)
from rlformulate.studies.online_eval.analysis import (
    check_table,
    mean_sd,
    read_table,
    stars,
    summarize,
)

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT / "configs/matb/online_eval.yaml"
QUICK = ROOT / "configs/matb/online_eval.quick.yaml"


def _table(cells: dict) -> pd.DataFrame:
    """{(agent, condition, metric): [values, one per participant]} -> long format (participants numbered per agent)."""
    rows = []
    for (agent, cond, metric), values in cells.items():
        for i, v in enumerate(values):
            rows.append({"participant": f"{agent}{i}", "agent": agent, "condition": cond, "metric": metric, "value": v})
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------------- analysis


def test_mean_and_sample_sd_by_agent_and_condition():
    table = _table({("RB", "UL", "m"): [2, 4, 4, 4, 5, 5, 7, 9], ("RL", "UL", "m"): [1.0, 3.0],
                    ("RL", "overall", "m"): [10.0]})
    s = summarize(table).set_index(["agent", "condition"])
    assert s.loc[("RB", "UL"), "n"] == 8
    assert s.loc[("RB", "UL"), "mean"] == pytest.approx(5.0)
    assert s.loc[("RB", "UL"), "sd"] == pytest.approx(math.sqrt(32 / 7))  # sample SD (ddof 1): sum of squares 32
    assert s.loc[("RL", "UL"), "mean"] == pytest.approx(2.0) and s.loc[("RL", "UL"), "sd"] == pytest.approx(math.sqrt(2))
    assert math.isnan(s.loc[("RL", "overall"), "sd"])  # one participant: no SD
    assert mean_sd(5.0, math.sqrt(32 / 7)) == "5.00 (2.14)" and mean_sd(float("nan"), 1.0) == "-"
    assert mean_sd(10.0, float("nan")) == "10.00"


def test_a_participants_repeated_cell_counts_once_as_its_mean_and_nan_is_left_out():
    table = pd.DataFrame([
        {"participant": 1, "agent": "RB", "condition": "NL", "metric": "m", "value": 1.0},
        {"participant": 1, "agent": "RB", "condition": "NL", "metric": "m", "value": 3.0},  # same cell: mean 2
        {"participant": 2, "agent": "RB", "condition": "NL", "metric": "m", "value": 6.0},
        {"participant": 3, "agent": "RB", "condition": "NL", "metric": "m", "value": float("nan")},  # not measured
    ])
    s = summarize(table).iloc[0]
    assert (s["n"], s["mean"], s["sd"]) == (2, pytest.approx(4.0), pytest.approx(math.sqrt(8)))


def test_mann_whitney_on_a_known_small_example():
    # x entirely below y: U of x = 0; exact two-sided p = 2 / C(6, 3) = 0.1
    table = _table({("RB", "overall", "m"): [1, 2, 3], ("RL", "overall", "m"): [4, 5, 6]})
    t = mann_whitney(table).iloc[0]
    assert (t["agent_a"], t["agent_b"], t["n_a"], t["n_b"]) == ("RB", "RL", 3, 3)
    assert t["U"] == 0.0 and t["p"] == pytest.approx(0.1) and t["stars"] == "ns"
    # U = rank sum of the first sample - n(n+1)/2: ranks of [1, 4, 6] among [1..7] are 1, 4, 6 -> 11 - 6 = 5
    table = _table({("RB", "UL", "m"): [1, 4, 6], ("RLFT", "UL", "m"): [2, 3, 5, 7]})
    assert mann_whitney(table).iloc[0]["U"] == 5.0


def test_mann_whitney_matches_scipy_on_a_fixture_with_ties_for_every_pair_and_condition():
    rng = np.random.default_rng(7)
    cells = {}
    for agent, shift in (("RB", 0.0), ("RL", 1.5), ("RLFT", 0.4)):
        for cond in ("UL", "NL", "OL", "overall"):
            cells[(agent, cond, "tracking_rmse_px")] = list(np.round(rng.normal(20 + shift, 1.0, 9), 0))  # ties
    tests = mann_whitney(_table(cells))
    assert len(tests) == 3 * 4  # three pairs per condition
    assert list(tests[["agent_a", "agent_b"]].drop_duplicates().itertuples(index=False, name=None)) == [
        ("RB", "RL"), ("RB", "RLFT"), ("RL", "RLFT")]
    for r in tests.itertuples():
        ref = mannwhitneyu(cells[(r.agent_a, r.condition, r.metric)], cells[(r.agent_b, r.condition, r.metric)],
                           alternative="two-sided")
        assert r.U == pytest.approx(ref.statistic) and r.p == pytest.approx(ref.pvalue)
        assert r.stars == stars(ref.pvalue)
    assert (tests["stars"] != "ns").any()  # RL's shift of 1.5 sd is found somewhere


def test_stars_follow_the_papers_thresholds():
    assert [stars(p) for p in (0.0009, 0.001, 0.009, 0.01, 0.049, 0.05, float("nan"))] == [
        "***", "**", "**", "*", "*", "ns", ""]


def test_analyze_writes_summary_tests_and_one_plot_per_metric(tmp_path):
    table = _table({("RB", c, m): [1.0, 2.0, 3.0, 4.0] for c in ("UL", "OL") for m in ("a", "b")}
                   | {("RL", c, m): [5.0, 6.0, 7.0, 8.0] for c in ("UL", "OL") for m in ("a", "b")})
    result = analyze(table, tmp_path / "out", "t")
    assert sorted(result.files) == ["plot:a", "plot:b", "summary", "tests"]
    assert pd.read_csv(result.files["tests"])["p"].tolist() == pytest.approx([2 / 70] * 4)  # exact: 2 / C(8, 4)
    assert (pd.read_csv(result.files["tests"])["stars"] == "*").all()
    assert all(result.files[f"plot:{m}"].stat().st_size > 1000 for m in "ab")


@pytest.mark.parametrize("drop, column", [("metric", "metric"), ("value", "value"), ("participant", "participant")])
def test_a_table_without_a_column_is_refused_naming_it(drop, column):
    table = _table({("RB", "UL", "m"): [1.0]}).drop(columns=[drop])
    with pytest.raises(ConfigError, match=f"column '{column}' is missing"):
        check_table(table, "t.csv")


def test_a_non_numeric_value_is_refused_naming_the_row():
    table = _table({("RB", "UL", "m"): [1.0, 2.0]}).astype({"value": object})
    table.loc[1, "value"] = "fast"
    with pytest.raises(ConfigError, match=r"'value' is not a number in row 1 \('fast'\)"):
        check_table(table, "t.csv")


def test_cli_analyze_reads_csv_and_parquet_prints_both_tables_and_exits_2_on_a_bad_table(tmp_path, capsys):
    table = _table({("RB", "UL", "tracking_rmse_px"): [2, 4, 4, 4, 5, 5, 7, 9],
                    ("RL", "UL", "tracking_rmse_px"): [10, 11, 12, 13]})
    table.to_csv(tmp_path / "t.csv", index=False)
    table.to_parquet(tmp_path / "t.parquet", index=False)
    assert main(["analyze", str(tmp_path / "t.csv"), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "5.00 (2.14)" in out and "11.50 (1.29)" in out and "RB vs RL" in out and "**" in out  # p = 2/495
    assert (tmp_path / "out/summary.csv").is_file() and (tmp_path / "out/plots/tracking_rmse_px.png").is_file()
    assert read_table(tmp_path / "t.parquet").equals(read_table(tmp_path / "t.csv"))
    table.drop(columns=["condition"]).to_csv(tmp_path / "bad.csv", index=False)
    assert main(["analyze", str(tmp_path / "bad.csv")]) == 2
    assert "column 'condition' is missing" in capsys.readouterr().err
    assert main(["analyze", str(tmp_path / "none.csv")]) == 2


# ---------------------------------------------------------------------------------------------- plan


def test_assignment_is_seeded_balanced_and_each_participant_meets_rb_once():
    agents, rb_first = assign_agents(19, ["RL", "RLFT"], seed=0)
    assert (agents.count("RL"), agents.count("RLFT")) == (10, 9)
    assert sum(rb_first) == 10
    assert assign_agents(19, ["RL", "RLFT"], seed=0) == (agents, rb_first)
    assert assign_agents(19, ["RL", "RLFT"], seed=1) != (agents, rb_first)
    cfg = load_config(PAPER)
    sessions = plan_sessions(cfg)
    assert len(sessions) == 38 and len({s.name for s in sessions}) == 38
    for pid in range(1000, 1019):
        mine = [s for s in sessions if s.participant == pid]
        assert sorted(s.agent for s in mine)[0] == "RB" and {s.order for s in mine} == {1, 2}
        assert mine[0].scenario_seed == mine[1].scenario_seed  # the same scripted scenario twice
        assert mine[1].agent == "RB" if mine[0].agent != "RB" else mine[1].agent in ("RL", "RLFT")
    only_rl = load_config(PAPER, ["agents.second=[RL]"])
    assert {s.agent for s in plan_sessions(only_rl)} == {"RB", "RL"}


def test_block_schedule_is_the_papers_seven_blocks_of_7_5_minutes():
    blocks = block_schedule(load_config(PAPER))
    assert [b.condition for b in blocks] == ["OL", "UL", "OL", "NL", "UL", "NL", "OL"]
    assert [(b.start_step, b.end_step) for b in blocks[:2]] == [(0, 90), (90, 180)]  # 450 s / 5 s per decision
    assert blocks[-1].end_step == 630  # 52.5 min
    quick = block_schedule(load_config(QUICK))
    assert [b.end_step - b.start_step for b in quick] == [12] * 7


@pytest.mark.parametrize("override, field", [
    ("session.block_s=7", "session.block_s"),
    ("session.schedule=[OL, XL]", "session.schedule.1"),
    ("participants.n=0", "participants.n"),
    ("agents.rl=random", "agents.rl"),
    ("agents.second=[RL, RL]", "agents.second"),
    ("agents.finetune.n_steps_per_epoch=900", "agents.finetune"),
    ("dataset.source=file", "dataset"),
    ("agents.finetune.steps=3", "agents.finetune.steps"),
])
def test_a_bad_config_exits_2_naming_the_field(override, field, capsys):
    assert main(["validate", str(QUICK), "--set", override]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err


def test_shipped_configs_validate(capsys):
    assert main(["validate", str(QUICK)]) == 0
    assert "4 participants, 8 sessions (RB 4, RL 2, RLFT 2); 7 blocks of 60 s" in capsys.readouterr().out


def test_an_rl_reference_not_in_the_registry_is_refused_naming_agents_rl(tmp_path):
    from rlformulate.data.table import load_dataset
    from rlformulate.studies.online_eval.plan import resolve_rl_agent

    cfg = load_config(QUICK, ["agents.rl=models:/nope-policy@champion"])
    frame = pd.DataFrame({"episode": [0, 0], "step": [0, 1], "f": [0.0, 1.0], "action": [0, 1], "r.c": [0.0, 1.0],
                          "terminal": [False, False], "truncated": [False, True]})
    frame.to_csv(tmp_path / "t.csv", index=False)
    from rlformulate.config.sections import TableSchemaConfig

    dataset = load_dataset(tmp_path / "t.csv", TableSchemaConfig(features={"task": ["f"]}, reward_components=["c"],
                                                                 propensity=None, behavior_policy=None, action_size=5))
    with pytest.raises(ConfigError, match=r"agents.rl: policy reference 'models:/nope-policy@champion': "
                       r"not in the model.*a winning random baseline registers none, but its best trained candidate is "
                       r"'models:/nope-policy@best-trained'.*'study:<study-dir>/<candidate>'"):
        resolve_rl_agent(cfg, dataset, f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path)
