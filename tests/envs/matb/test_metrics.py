"""The paper's per-session MATB-II metrics, on hand-made step logs with hand-computed answers."""

import itertools
import math

import numpy as np
import pytest

from rlformulate.envs.matb import METRICS, MATBEnv, SessionMetrics, rule_based_action
from rlformulate.envs.matb.tasks import SystemMonitoring

_CLOCK = itertools.count(5.0, 5.0)  # end times of the hand-made 5 s decisions


def _info(cond, rmse=0.0, sys_rt=(), sys_auto_rt=(), misses=0, tank_s_out=0.0, com_rt=(), com_auto_rt=(),
          timeouts=0, errors=0, t=None, resolved=None):
    """One decision's info; its events began in the decision itself unless ``resolved`` gives
    ``(sysmon, comm)`` lists of ``(onset, outcome, s from onset)`` explicitly."""
    t = next(_CLOCK) if t is None else t
    if resolved is None:
        on = t - 1.0
        resolved = ([(on, "hit", x) for x in sys_rt] + [(on, "auto", x) for x in sys_auto_rt] + [(on, "miss", 30.0)] * misses,
                    [(on, "hit", x) for x in com_rt] + [(on, "auto", x) for x in com_auto_rt]
                    + [(on, "timeout", 20.0)] * timeouts + [(on, "error", 15.0)] * errors)
    return {"condition": cond, "t_s": t, "performance": {
        "track_rmse_px": rmse, "sysmon_hits": len(sys_rt), "sysmon_misses": misses, "sysmon_false_alarms": 3,
        "sysmon_auto_fixes": len(sys_auto_rt), "sysmon_response_times": list(sys_rt),
        "sysmon_auto_response_times": list(sys_auto_rt), "resman_tanks_out": 0, "resman_tank_s_out": tank_s_out,
        "comm_hits": len(com_rt), "comm_auto_hits": len(com_auto_rt), "comm_timeouts": timeouts,
        "comm_errors": errors, "comm_false_responses": 2, "comm_response_times": list(com_rt),
        "comm_auto_response_times": list(com_auto_rt), "sysmon_resolved": resolved[0], "comm_resolved": resolved[1]}}


def _table(m):
    return {(r["condition"], r["metric"]): r["value"] for r in m.rows()}


def test_metric_names_and_row_layout_are_the_contract():
    assert list(METRICS) == [
        "tracking_rmse_px", "sysmon_response_s", "sysmon_failure_pct", "resman_failure_pct", "comms_response_s",
        "comms_failure_pct", "automation_freq_tracking", "automation_freq_sysmon", "automation_freq_resman",
        "automation_freq_comms", "action_change_rate"]
    m = SessionMetrics()
    m.add(_info("UL", rmse=10.0), 0)
    rows = m.rows()
    assert [(r["condition"], r["metric"]) for r in rows] == [(c, k) for c in ("UL", "NL", "OL", "overall")
                                                            for k in METRICS]
    assert all(set(r) == {"condition", "metric", "value"} and isinstance(r["value"], float) for r in rows)
    t = _table(m)
    assert all(math.isnan(t[("NL", k)]) for k in METRICS)  # a condition never seen


def test_hand_made_session_gives_the_hand_computed_metrics():
    m = SessionMetrics()
    # UL: two decisions, actions 0 then 2 (tracking)
    m.add(_info("UL", rmse=3.0, sys_rt=[2.0], tank_s_out=1.0), 0)
    m.add(_info("UL", rmse=4.0, sys_auto_rt=[1.0], misses=1, tank_s_out=0.0), 2)
    # OL: three decisions, actions 2, 4, 4
    m.add(_info("OL", rmse=6.0, sys_rt=[5.0, 7.0], com_rt=[12.0], tank_s_out=4.0), 2)
    m.add(_info("OL", rmse=8.0, misses=2, com_auto_rt=[9.0], timeouts=1), 4)
    m.add(_info("OL", rmse=0.0, errors=1, tank_s_out=2.0), 4)
    t = _table(m)
    # tracking: RMS of the per-step RMS values
    assert t[("UL", "tracking_rmse_px")] == pytest.approx(math.sqrt((9 + 16) / 2))
    assert t[("OL", "tracking_rmse_px")] == pytest.approx(math.sqrt((36 + 64 + 0) / 3))
    assert t[("overall", "tracking_rmse_px")] == pytest.approx(math.sqrt((9 + 16 + 36 + 64) / 5))
    # sysmon: response over the operator's fixes; failures = misses / (fixed by anyone + missed)
    assert t[("UL", "sysmon_response_s")] == pytest.approx(2.0)
    assert t[("UL", "sysmon_failure_pct")] == pytest.approx(100 / 3)
    assert t[("OL", "sysmon_response_s")] == pytest.approx(6.0)
    assert t[("OL", "sysmon_failure_pct")] == pytest.approx(50.0)
    assert t[("overall", "sysmon_response_s")] == pytest.approx((2 + 5 + 7) / 3)
    assert t[("overall", "sysmon_failure_pct")] == pytest.approx(100 * 3 / 7)
    # resman: tank-seconds out of range over 2 tanks x 5 s per decision
    assert t[("UL", "resman_failure_pct")] == pytest.approx(100 * 1 / 20)
    assert t[("OL", "resman_failure_pct")] == pytest.approx(100 * 6 / 30)
    assert t[("overall", "resman_failure_pct")] == pytest.approx(100 * 7 / 50)
    # comms: none in UL; OL has 2 correct (the operator's at 12 s, automation's at 9 s), a timeout, an error
    assert math.isnan(t[("UL", "comms_response_s")]) and math.isnan(t[("UL", "comms_failure_pct")])
    assert t[("OL", "comms_response_s")] == pytest.approx(12.0)
    assert t[("OL", "comms_failure_pct")] == pytest.approx(50.0)
    assert t[("overall", "comms_failure_pct")] == pytest.approx(50.0)
    # automation frequency: share of decisions automating each task
    assert t[("UL", "automation_freq_tracking")] == pytest.approx(0.5)
    assert t[("UL", "automation_freq_comms")] == 0.0
    assert t[("OL", "automation_freq_tracking")] == pytest.approx(1 / 3)
    assert t[("OL", "automation_freq_comms")] == pytest.approx(2 / 3)
    assert t[("overall", "automation_freq_comms")] == pytest.approx(2 / 5)
    assert t[("overall", "automation_freq_sysmon")] == 0.0 and t[("overall", "automation_freq_resman")] == 0.0
    # change rate: actions 0, 2 | 2, 4, 4: UL has one decision with a predecessor (changed);
    # OL's first decision follows UL's last (2 -> 2, no change), then 2 -> 4 (change), 4 -> 4
    assert t[("UL", "action_change_rate")] == pytest.approx(1.0)
    assert t[("OL", "action_change_rate")] == pytest.approx(1 / 3)
    assert t[("overall", "action_change_rate")] == pytest.approx(2 / 4)


def test_a_lone_first_decision_has_no_change_rate_and_missing_keys_are_named():
    m = SessionMetrics()
    m.add(_info("NL", rmse=1.0), 3)
    t = _table(m)
    assert math.isnan(t[("NL", "action_change_rate")]) and t[("NL", "automation_freq_resman")] == 1.0
    assert math.isnan(t[("NL", "sysmon_response_s")]) and math.isnan(t[("NL", "sysmon_failure_pct")])
    bad = _info("NL")
    del bad["performance"]["resman_tank_s_out"]
    with pytest.raises(KeyError, match="resman_tank_s_out"):
        m.add(bad, 0)


def test_metrics_of_a_simulated_session_agree_with_its_reward_components():
    env = MATBEnv(schedule=[("UL", 60), ("OL", 120)], participant=2)
    obs, _ = env.reset(seed=4)
    m, in_range, n, autos = SessionMetrics(), {"UL": 0.0, "OL": 0.0}, {"UL": 0, "OL": 0}, []
    trunc = False
    while not trunc:
        a = rule_based_action(obs) if len(autos) % 3 else 1
        obs, _, _, trunc, info = env.step(a)
        m.add(info, a)
        in_range[info["condition"]] += info["reward_components"]["resman_in_range"]
        n[info["condition"]] += 1
        autos.append(a)
        perf = info["performance"]
        assert len(perf["sysmon_auto_response_times"]) == perf["sysmon_auto_fixes"]
        # automation fixes 1 s after the onset, or after it was switched on for an older failure
        assert all(0.99 <= rt <= SystemMonitoring.TIMEOUT_S for rt in perf["sysmon_auto_response_times"])
    t = _table(m)
    for c in ("UL", "OL"):  # resman_in_range counts tank-seconds in range: the complement
        assert t[(c, "resman_failure_pct")] == pytest.approx(100 * (1 - in_range[c] / (10 * n[c])))
    assert t[("overall", "automation_freq_sysmon")] == pytest.approx(np.mean(np.array(autos) == 1))
    assert math.isnan(t[("UL", "comms_response_s")])


def test_an_event_counts_in_the_condition_of_its_onset_not_of_its_resolution():
    """A prompt of an NL decision's last seconds that times out in UL, and a failure of NL fixed in OL."""
    m = SessionMetrics()
    m.add(_info("OL", t=5.0, resolved=([], [])), 0)
    m.add(_info("NL", t=10.0, resolved=([], [])), 0)  # both events begin here, at 7 s and 9 s
    m.add(_info("UL", t=15.0, resolved=([], [(9.0, "timeout", 20.0)])), 0)
    m.add(_info("OL", t=20.0, resolved=([(7.0, "hit", 12.5)], [(16.0, "hit", 3.0)])), 0)
    t = _table(m)
    assert math.isnan(t[("UL", "comms_failure_pct")])  # nothing began in UL
    assert t[("NL", "comms_failure_pct")] == 100.0 and t[("NL", "sysmon_response_s")] == 12.5
    assert t[("OL", "comms_response_s")] == 3.0 and math.isnan(t[("OL", "sysmon_response_s")])
    assert t[("overall", "comms_failure_pct")] == 50.0
    with pytest.raises(ValueError, match="out of order"):
        m.add(_info("OL", t=10.0), 0)


def test_a_simulated_session_has_no_comms_in_underload_and_counts_every_event_once():
    """A prompt carried over from OL into UL (participant 0, seed 0, no automation) stays OL's."""
    env = MATBEnv(schedule=[("OL", 60), ("UL", 30)], participant=0)
    obs, _ = env.reset(seed=0)
    m, trunc, counted, in_ul = SessionMetrics(), False, {"sys": 0, "com": 0}, 0
    while not trunc:
        obs, _, _, trunc, info = env.step(0)
        m.add(info, 0)
        p = info["performance"]
        assert len(p["sysmon_resolved"]) == p["sysmon_hits"] + p["sysmon_auto_fixes"] + p["sysmon_misses"]
        assert len(p["comm_resolved"]) == p["comm_hits"] + p["comm_auto_hits"] + p["comm_timeouts"] + p["comm_errors"]
        counted["sys"] += len(p["sysmon_resolved"])
        counted["com"] += len(p["comm_resolved"])
        in_ul += len(p["comm_resolved"]) if info["condition"] == "UL" else 0
    assert in_ul >= 1  # resolved during UL ...
    t = _table(m)
    assert math.isnan(t[("UL", "comms_failure_pct")]) and math.isnan(t[("UL", "comms_response_s")])  # ... counted in OL
    by = m._by  # every event is in exactly one condition and in overall
    assert by["OL"].com_resolved == by["overall"].com_resolved == counted["com"]
    assert sum(by[c].sys_resolved for c in ("UL", "OL")) == by["overall"].sys_resolved == counted["sys"] > 0
