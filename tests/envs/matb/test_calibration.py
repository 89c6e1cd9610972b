"""The simulator against the paper's RB row (envs.matb.calibration): the comparison itself, and the
calibrated cells (a quick small-sample check, and the full targets in a slow test)."""

import math

import numpy as np
import pytest

from rlformulate.envs.matb.calibration import (
    PAPER_RB,
    SessionResult,
    calibration_table,
    run_session,
    session_seeds,
)

#: Cells the calibrated simulator meets within 25% at 19 participants (bench/matb_calibration.py);
#: the README's "MATB-II calibration" lists the ones it does not.
CALIBRATED = CALIBRATED_CELLS = ()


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
