"""Each MATB-II task's mechanics against its published parameters (shared/FACTS.md)."""

import math

import numpy as np
import pytest

from rlformulate.envs.matb.randomness import RandomStream
from rlformulate.envs.matb.schedule import CONDITIONS
from rlformulate.envs.matb.tasks import (
    PUMPS,
    Communications,
    ResourceManagement,
    SystemMonitoring,
    Tracking,
)


def _stream(seed=0):
    return RandomStream(np.random.default_rng(seed))


def _run_sysmon(sm, t0, t1):
    """200 ms updates ending at t0+0.2, ..., t1; returns {t: failing gauges after the update}."""
    out = {}
    for k in range(round(t0 * 5) + 1, round(t1 * 5) + 1):
        sm.update(k / 5)
        out[round(k / 5, 1)] = list(sm.failing)
    return out


# ---------------------------------------------------------------- system monitoring
def test_sysmon_pointers_random_walk_in_normal_zone():
    sm = SystemMonitoring(_stream())
    prev = list(sm.pos)
    seen = set()
    for k in range(1, 2001):
        sm.update(k / 5)
        for p, q in zip(prev, sm.pos):
            assert abs(p - q) == 1  # +-1 every 200 ms
            assert 3 <= q <= 7
        seen.update(sm.pos)
        prev = list(sm.pos)
    assert seen == {3, 4, 5, 6, 7}
    assert sm.gauges_out == 0 and sm.lights_out == 0


def test_sysmon_scale_failure_times_out_after_the_timeout_as_a_miss():
    # the timeout is calibrated (30 s; OpenMATB's default is 10 s): see tasks.SystemMonitoring
    timeout = SystemMonitoring.TIMEOUT_S
    assert timeout == 30.0
    sm = SystemMonitoring(_stream())
    assert sm.start_failure(2, 0.0, side=1)
    failing = _run_sysmon(sm, 0.0, timeout + 2.0)
    assert failing[round(timeout - 0.2, 1)] == [2] and failing[timeout] == []
    assert sm.misses == 1 and sm.hits == 0 and sm.auto_fixes == 0
    sm2 = SystemMonitoring(_stream())
    sm2.start_failure(2, 0.0, side=-1)
    n = round(timeout * 5)
    for k in range(1, n):
        sm2.update(k / 5)
        assert 8 <= sm2.pos[2] <= 10 and sm2.gauges_out == 1  # failure zone 8-10
    sm2.update(timeout)
    sm2.update(timeout + 0.2)
    assert 3 <= sm2.pos[2] <= 7 and sm2.gauges_out == 0  # back in the normal zone


def test_sysmon_lights_default_and_flip_on_failure():
    sm = SystemMonitoring(_stream())
    assert sm.light_on == [True, False]  # F5 on, F6 off
    sm.start_failure(4, 0.0)
    sm.start_failure(5, 0.0)
    assert sm.light_on == [False, True] and sm.lights_out == 2
    assert not sm.start_failure(4, 0.2)  # already failing: ignored


def test_sysmon_automation_solves_a_failure_after_1_s():
    sm = SystemMonitoring(_stream())
    sm.set_automated(True, 0.0)
    sm.start_failure(4, 0.0)
    failing = _run_sysmon(sm, 0.0, 2.0)
    assert failing[0.8] == [4] and failing[1.0] == []
    assert sm.auto_fixes == 1 and sm.misses == 0 and sm.light_on == [True, False]


def test_sysmon_automation_leaves_a_failure_already_pending_to_its_timeout():
    # OpenMATB arms the solver at a failure's onset: one that began before automation keeps its
    # 30 s timeout (the old simulator fixed it 1 s after automation started, at t = 4.0)
    sm = SystemMonitoring(_stream())
    sm.start_failure(0, 0.0, side=1)
    _run_sysmon(sm, 0.0, 3.0)
    sm.set_automated(True, 3.0)
    failing = _run_sysmon(sm, 3.0, 31.0)
    assert failing[4.0] == [0] and failing[29.8] == [0] and failing[30.0] == []
    assert sm.auto_fixes == 0 and sm.misses == 1 and sm.resolved == [(0.0, "miss", 30.0)]


def test_sysmon_solver_timer_ending_after_automation_is_off_is_a_miss():
    # armed at onset (0.0); automation off at 0.6; OpenMATB's 1 s timer still ends it at 1.0,
    # with negative feedback
    sm = SystemMonitoring(_stream())
    sm.set_automated(True, 0.0)
    sm.start_failure(2, 0.0, side=-1)
    _run_sysmon(sm, 0.0, 0.6)
    sm.set_automated(False, 0.6)
    failing = _run_sysmon(sm, 0.6, 2.0)
    assert failing[0.8] == [2] and failing[1.0] == []
    assert sm.misses == 1 and sm.auto_fixes == 0


def test_sysmon_keys_do_not_respond_while_automated():
    sm = SystemMonitoring(_stream())
    sm.start_failure(1, 0.0, side=1)
    sm.set_automated(True, 1.0)
    assert sm.press(1, 2.0) is None and sm.press(3, 2.0) is None
    assert sm.hits == 0 and sm.false_alarms == 0 and sm.failing == [1]
    sm.set_automated(False, 3.0)
    assert sm.press(1, 3.5) is True and sm.response_times == [pytest.approx(3.5)]


def test_sysmon_press_hit_and_false_alarm():
    sm = SystemMonitoring(_stream())
    sm.start_failure(1, 2.0, side=1)
    assert sm.press(1, 3.4)
    assert sm.hits == 1 and sm.response_times == [pytest.approx(1.4)]
    assert not sm.press(1, 3.6)  # no failure any more
    assert not sm.press(5, 3.6)
    assert sm.false_alarms == 2 and sm.failing == []


# ---------------------------------------------------------------- tracking
def _zero_crossing_period(values, dt):
    v = np.asarray(values)
    up = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0))
    return float(np.mean(np.diff(up))) * dt


def test_tracking_sine_periods_and_amplitude():
    trk = Tracking(half_size_px=100.0)
    xs, ys = [], []
    for _ in range(20000):  # 400 s
        trk.advance(1)
        xs.append(trk.x)
        ys.append(trk.y)
    assert _zero_crossing_period(xs, 0.02) == pytest.approx(2 * math.pi / 0.005 * 0.02, rel=0.01)  # ~25.1 s
    assert _zero_crossing_period(ys, 0.02) == pytest.approx(2 * math.pi / 0.006 * 0.02, rel=0.01)  # ~20.9 s
    assert max(xs) == pytest.approx(80.0, abs=0.01) and min(ys) == pytest.approx(-80.0, abs=0.01)  # 0.8 * 100


def test_tracking_joystick_is_rate_control():
    free, pushed = Tracking(), Tracking()
    free.advance(50)
    pushed.advance(50, jx=0.5, jy=-1.0)
    assert pushed.x - free.x == pytest.approx(25.0)  # 0.5 px/update for 50 updates
    assert pushed.y - free.y == pytest.approx(-50.0)


def test_tracking_cursor_stays_in_the_reticle():
    trk = Tracking(half_size_px=100.0)
    trk.advance(500, jx=1.0)
    assert trk.x == pytest.approx(100.0)
    trk.advance(5, jx=-1.0)  # the push outward was neutralised: it comes back at once
    assert trk.x < 100.0


def test_tracking_automation_moves_1_px_per_update_to_the_centre():
    trk = Tracking()
    trk.advance(60, jx=1.0, jy=1.0)  # push the cursor off-centre
    ref = Tracking()
    ref.advance(60, jx=1.0, jy=1.0)
    trk.automated = True
    trk.advance(20)
    ref.advance(20)
    assert ref.x - trk.x == pytest.approx(20.0) and ref.y - trk.y == pytest.approx(20.0)
    trk.advance(500)
    assert trk.error_px < 2.0  # then holds it at the centre


def test_tracking_target_radius_and_difficulty_mapping():
    assert Tracking(100.0).target_radius_px == pytest.approx(25.0)  # default proportion 0.25
    for cond in CONDITIONS.values():
        trk = Tracking(100.0, cond.target_proportion)
        assert trk.target_radius_px == pytest.approx(100.0 * (1 - cond.difficulty))
    trk = Tracking(100.0, 0.25)
    sq, inside = trk.advance(3000)  # 60 s with no input
    # Reference: OpenMATB's phase recurrence x = x + incr if x < 2*pi else 0, written out.
    px = py = 0.0
    ref_sq, ref_in = 0.0, 0
    for _ in range(3000):
        px = px + 0.005 if px < 2 * math.pi else 0.0
        py = py + 0.006 if py < 2 * math.pi else 0.0
        e2 = (80 * math.sin(px)) ** 2 + (80 * math.sin(py)) ** 2
        ref_sq += e2
        ref_in += e2 <= 25.0 ** 2
    assert inside == ref_in and sq == pytest.approx(ref_sq, rel=1e-9)


# ---------------------------------------------------------------- resource management
@pytest.mark.parametrize("leak", [800.0] + [c.leak_per_min for c in CONDITIONS.values()])
def test_resman_tanks_a_and_b_drain_at_the_leak_rate_with_pumps_off(leak):
    rm = ResourceManagement(leak)
    for k in range(1, 31):  # 60 s of 2 s updates
        rm.update(2.0 * k)
    assert rm.level[0] == pytest.approx(2500.0 - leak)
    assert rm.level[1] == pytest.approx(2500.0 - leak)
    assert rm.level[2:4] == [1000.0, 1000.0]


def test_resman_leak_mapping_is_1200_d():
    assert [c.leak_per_min for c in CONDITIONS.values()] == pytest.approx([300.0, 660.0, 1020.0])


@pytest.mark.parametrize("pump", range(8))
def test_resman_each_pump_moves_its_listed_flow_per_minute(pump):
    rm = ResourceManagement(0.0)
    rm.level[0] = rm.level[1] = 2000.0  # room on both sides
    rm.toggle(pump)
    before = list(rm.level)
    for k in range(1, 31):
        rm.update(2.0 * k)
    src, dst, flow = PUMPS[pump]
    assert flow == [800, 600, 800, 600, 600, 600, 400, 400][pump]
    assert rm.level[dst] - before[dst] == pytest.approx(flow)
    expected_src = before[src] - flow if src < 4 else before[src]  # E and F are unlimited
    assert rm.level[src] == pytest.approx(expected_src)


def test_resman_start_levels_and_range():
    rm = ResourceManagement()
    assert rm.level == [2500.0, 2500.0, 1000.0, 1000.0, 3000.0, 3000.0]
    rm.level[0], rm.level[1] = 1900.0, 3050.0
    assert rm.out_of_range(0) == pytest.approx(100.0) and rm.out_of_range(1) == pytest.approx(50.0)
    assert rm.tanks_out == 2


def test_resman_full_and_empty_tanks_switch_pumps_off():
    rm = ResourceManagement(0.0)
    rm.level[0] = 3990.0
    rm.toggle(1)  # E -> A
    rm.update(2.0)
    assert rm.level[0] == pytest.approx(4000.0) and rm.pump[1] == 0
    rm.level[2] = 10.0
    rm.level[0] = 2000.0
    rm.toggle(0)  # C -> A, C nearly empty
    rm.update(4.0)
    assert rm.level[2] == pytest.approx(0.0) and rm.level[0] == pytest.approx(2010.0) and rm.pump[0] == 0


def test_resman_failed_pump_moves_nothing_then_returns_off():
    rm = ResourceManagement(0.0)
    rm.toggle(1)
    rm.fail_pump(1, 0.0, 10.0)
    rm.toggle(1)  # no effect while failed
    for k in range(1, 5):
        rm.update(2.0 * k)
    assert rm.level[0] == 2500.0 and rm.pump[1] == -1
    rm.update(10.0)
    assert rm.pump[1] == 0


def test_resman_automation_is_openmatbs_heuristic():
    rm = ResourceManagement(0.0)
    rm.automated = True
    rm.level[:4] = [2450.0, 2551.0, 1000.0, 1000.0]
    rm.pump[5] = -1  # F->D failed: left alone
    rm._automate()
    # pumps C->A, E->A (A at 2450: on); D->B, F->B (B at 2551: off, after F->B was first
    # switched on as a pump from an unlimited tank); E->C on; A->B: A below B's target -> off;
    # B->A: B (2551) >= A's target (2500) >= A (2450) -> on
    assert rm.pump == [1, 1, 0, 0, 1, -1, 0, 1]
    rm.level[:2] = [2500.0, 2500.0]
    rm._automate()
    # inside 2450-2550 the target rule keeps D->B off, but F->B (off, from F) is switched on;
    # A and B equal at their target: both A<->B pumps on
    assert rm.pump == [1, 1, 0, 1, 1, -1, 1, 1]
    rm.automated = False
    rm.toggle(2)
    assert rm.pump[2] == 1
    rm.automated = True
    rm.toggle(2)
    assert rm.pump[2] == 1  # keys do not respond while automated


def test_resman_automation_keeps_a_and_b_in_range_at_overload():
    rm = ResourceManagement(CONDITIONS["OL"].leak_per_min)
    rm.automated = True
    for k in range(1, 451):  # 15 min
        rm.update(2.0 * k)
        assert rm.tanks_out == 0


# ---------------------------------------------------------------- communications
def test_comm_target_is_5_to_6_mhz_away_inside_the_band():
    rng = np.random.default_rng(1)
    for _ in range(300):
        cm = Communications(_stream(int(rng.integers(1 << 30))))
        radio, off = int(rng.integers(4)), int(rng.integers(50, 61))
        before = cm.freq[radio]
        cm.start_prompt(0.0, True, radio, off)
        target = cm.prompt[2]
        assert 50 <= abs(target - before) <= 60
        assert cm.F_MIN <= target <= cm.F_MAX and (cm.F_MIN, cm.F_MAX) == (1080, 1370)


def test_comm_deadline_is_20_s():
    cm = Communications(_stream())
    cm.start_prompt(3.0, True, 1, 55)
    for t in range(4, 23):
        cm.update(float(t))
        assert (cm.prompt is None) == (t >= 23)
    cm.update(23.0)
    assert cm.prompt is None and cm.timeouts == 1


def test_comm_correct_answer_is_a_hit_wrong_is_an_error():
    cm = Communications(_stream())
    cm.start_prompt(0.0, True, 2, 50)
    assert cm.selected == 0 and cm.radio_ok == 0.0
    cm.select(2)
    assert cm.radio_ok == 1.0 and cm.freq_ok == 0.0
    cm.tune(cm.prompt[2] - cm.freq[2])
    assert cm.freq_ok == 1.0
    assert cm.confirm(12.5) == "hit" and cm.response_times == [12.5]
    cm.start_prompt(20.0, True, 0, 50)
    cm.select(0)
    assert cm.confirm(25.0) == "error" and cm.errors == 1
    assert cm.confirm(26.0) == "false_response" and cm.false_responses == 1


def test_comm_other_callsign_needs_no_answer_and_audio_lasts_8_s():
    cm = Communications(_stream())
    cm.start_prompt(0.0, False, 0, 50)
    assert cm.prompt is None and cm.audio_playing(7.9) and not cm.audio_playing(8.0)
    cm.update(30.0)
    assert cm.timeouts == 0


def test_comm_automation_works_at_openmatbs_80_ms_rate_after_the_audio():
    # 3 radio moves (COM2 from NAV1) + 60 tunes + 1 confirm = 64 solver updates of 80 ms;
    # 12.5 per second from the audio's end (8 s): cumulative 12, 25, 37, 50, 62, 75 -> the 6th
    # second after the audio, t = 14 (the old simulator answered at t = 9)
    cm = Communications(_stream())
    cm.automated = True
    cm.start_prompt(0.0, True, 3, 60)
    target = cm.prompt[2]
    for t in range(1, 14):
        cm.update(float(t))
        assert cm.prompt is not None, t
    assert cm.selected == 3 and abs(cm.freq[3] - target) == 1  # 62 updates: 3 moves + 59 tunes
    cm.update(14.0)
    assert cm.prompt is None and cm.auto_hits == 1 and cm.freq[3] == target and cm.hits == 0
    assert cm.auto_response_times == [14.0]


def test_comm_keys_do_not_respond_while_automated():
    cm = Communications(_stream())
    cm.start_prompt(0.0, True, 2, 50)
    cm.automated = True
    before = cm.freq[2]
    cm.select(2)
    cm.tune(10)
    assert cm.selected == 0 and cm.freq[2] == before and cm.confirm(3.0) is None and cm.prompt is not None
