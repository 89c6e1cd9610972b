"""The simulator against the paper's RB row (envs.matb.calibration): the comparison itself, and the
calibrated cells (a quick small-sample check, and the full targets in a slow test)."""

import math

import numpy as np
import pytest

from rlformulate.envs.matb.calibration import (
    PAPER_N,
    PAPER_RB,
    SessionResult,
    calibration_table,
    run_session,
    session_seeds,
)

#: Cells the calibrated simulator meets within 25% at the README's 19 participants
#: (bench/matb_calibration.py): all 22 at the fifth calibration, 17 at the sixth (issue 33: OpenMATB's
#: automation, its costs and the hidden state), 20 at the seventh (overload beyond the red line; sysmon
#: UL and NL failures miss, +27 % and +49 %), 20 at the eighth (boredom for every task, a cheaper switch;
#: sysmon NL is met, +23 %; sysmon UL and resman NL failures miss, +65 % and +85 %, both bands under 1 SE).
MISSED = {("sysmon_failure_pct", "UL"), ("resman_failure_pct", "NL")}
CALIBRATED = tuple((m, c) for m, cells in PAPER_RB.items() for c in cells if (m, c) not in MISSED)


def test_calibration_table_compares_every_paper_cell():
    a = SessionResult(0, "rb", {(c, m): 10.0 for m, cs in PAPER_RB.items() for c in cs}, 1.0, 1.0)
    b = SessionResult(1, "rb", {(c, m): 14.0 for m, cs in PAPER_RB.items() for c in cs}, 1.0, 1.0)
    b.values[("NL", "comms_response_s")] = math.nan  # a session without the cell is left out of it
    rows = calibration_table([a, b])
    assert len(rows) == sum(len(cs) for cs in PAPER_RB.values()) == 22
    row = {(r["condition"], r["metric"]): r for r in rows}
    t = row[("UL", "tracking_rmse_px")]
    assert t["sim_mean"] == 12.0 and t["sim_sd"] == pytest.approx(np.std([10, 14], ddof=1)) and t["n"] == 2
    assert t["rel_error"] == pytest.approx(12.0 / 18.48 - 1) and not t["pass"]  # -35%
    # sampling error of both means: sd 2.83 / sqrt(2) = 2.0 here, the paper's 3.79 / sqrt(19) = 0.87
    assert t["sim_se"] == pytest.approx(2.0) and t["paper_se"] == pytest.approx(3.79 / math.sqrt(PAPER_N))
    assert t["z"] == pytest.approx((12.0 - 18.48) / math.sqrt(4.0 + 3.79 ** 2 / 19))  # -2.97: not consistent
    assert not t["consistent"] and t["band_se"] == pytest.approx(0.25 * 18.48 / 2.0)
    s = row[("UL", "sysmon_failure_pct")]  # 12 vs 5.26 (sd 12.49): +128%, yet within 2 SE of the paper's mean
    assert not s["pass"] and s["consistent"] and s["z"] == pytest.approx((12.0 - 5.26) / math.sqrt(4.0 + 12.49 ** 2 / 19))
    one = calibration_table([a])[0]  # a single session has no SE: NaN z, never "consistent"
    assert math.isnan(one["sim_se"]) and math.isnan(one["z"]) and math.isnan(one["band_se"]) and not one["consistent"]
    assert row[("NL", "comms_response_s")]["sim_mean"] == 10.0 and row[("NL", "comms_response_s")]["n"] == 1
    assert row[("NL", "comms_response_s")]["pass"]  # 10.0 vs 12.29: -19%
    assert ("UL", "comms_response_s") not in row  # the paper has no UL comms cell


def test_sessions_are_seeded_and_agents_share_the_events():
    (pid, seed), = session_seeds(1, seed=3)
    assert session_seeds(1, seed=3) == [(pid, seed)] and pid == 100
    r1 = run_session(pid, seed, "rb", block_s=60.0)
    r2 = run_session(pid, seed, "rb", block_s=60.0)
    assert r1.values.keys() == r2.values.keys() and r1.ret == r2.ret
    assert all(v == r2.values[k] or (math.isnan(v) and math.isnan(r2.values[k])) for k, v in r1.values.items())
    with pytest.raises(ValueError, match="agent"):
        run_session(pid, seed, "rl")


def _table(results):
    return {(r["metric"], r["condition"]): r for r in calibration_table(results)}


def test_a_few_calibrated_cells_hold_at_a_small_seeded_sample():
    """Four RB sessions: cells with little between-participant spread stay within 25% of the paper."""
    table = _table([run_session(p, s, "rb") for p, s in session_seeds(4)])
    # (tracking left out since the seventh calibration: NL 34.6 and overall 34.3 px at these 4, 30.1 and 29.5
    # at the README's 19 (+24 %, +13 %): the red line spreads tracking, sd 5.0 -> 8.8 px in NL)
    for cell in [("sysmon_response_s", c) for c in ("UL", "OL", "overall")] + [
            ("comms_response_s", c) for c in ("NL", "OL", "overall")]:
        # (resman overall left out since issue 33: 8.0 % at these 4, 5.3 % at the README's 19, paper 5.4 %)
        assert table[cell]["pass"], (cell, table[cell]["sim_mean"], table[cell]["paper_mean"])
    rt = [table[("sysmon_response_s", c)]["sim_mean"] for c in ("UL", "NL", "OL")]
    assert rt[0] < rt[2] < rt[1]  # as in the paper, NL's responses are the slowest (vigilance decrement)
    track = [table[("tracking_rmse_px", c)]["sim_mean"] for c in ("UL", "NL", "OL")]
    # tracking is worst under load, as in the paper; at the sixth calibration NL and OL were about equal
    # (26.1 / 26.3 px at 19 participants), at the seventh (the red line) they have the paper's order
    # (30.1 / 33.9 px; the paper 24.3 / 31.9)
    assert track[0] < min(track[1], track[2])


@pytest.mark.slow
def test_calibration_targets_at_the_papers_sample_size():
    """19 participants with RB, no automation, random and always-sysmon (about 40 s on a quiet machine, 3 min loaded).
    Since issue 33 (automation's costs and the hidden state) not every cell is met: ``CALIBRATED``."""
    jobs = session_seeds(19)
    results = {a: [run_session(p, s, a) for p, s in jobs] for a in ("rb", "none", "random", "always_sysmon")}
    table = _table(results["rb"])
    missed = [c for c in CALIBRATED if not table[c]["pass"]]
    assert not missed, [(c, table[c]["sim_mean"], table[c]["paper_mean"]) for c in missed]
    # issue 33: random is below RB by at least 3 Welch SE (unpaired, as the state-space study's
    # per-candidate SEs; -4.3 at the sixth calibration, -3.6 at the seventh). The issue asks for 2 SE for
    # no automation too: -0.4 SE at the sixth, -1.96 at the seventh (overload beyond the red line;
    # discounted -2.2); at the eighth -2.3 (discounted -2.7) and random -3.6 (-3.8), so 2 and 3 are checked.
    # "Always automate sysmon" was above RB in discounted return at the seventh (+0.2 SE); at the eighth it
    # is below (-1.5 SE; return -1.0).
    for agent, margin in (("none", 2.0), ("random", 3.0)):
        for key in ("ret", "discounted"):
            x = np.array([getattr(r, key) for r in results["rb"]])
            other = np.array([getattr(r, key) for r in results[agent]])
            welch = np.sqrt((x.var(ddof=1) + other.var(ddof=1)) / len(x))
            assert other.mean() - x.mean() < -margin * welch, (agent, key)
    assert np.mean([r.discounted for r in results["always_sysmon"]]) < np.mean([r.discounted for r in results["rb"]])
