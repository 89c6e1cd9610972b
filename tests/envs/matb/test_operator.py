"""The simulated operator: individual differences, workload monotonicity, physiology, RB agent."""

import math
from dataclasses import replace

import numpy as np
import pytest

from rlformulate.envs.matb import FEATURES, MATBEnv, rule_based_action
from rlformulate.envs.matb.operator import Participant
from rlformulate.envs.matb.operator_params import CALIBRATED
from rlformulate.envs.matb.physiology import SIGNALS, PhysiologySimulator

PIDS = range(9)


def _block_stats(condition, pid, policy=lambda obs: 0, seconds=450):
    env = MATBEnv(schedule=[(condition, seconds)], participant=pid)
    obs, _ = env.reset(seed=1000 + pid)
    rows, perf = [], []
    trunc = False
    while not trunc:
        obs, _, _, trunc, info = env.step(policy(obs))
        rows.append((obs, info["latent_workload"]))
        perf.append(info["performance"])
    keep = rows[6:]  # after the first 30 s window
    f = {name: float(np.mean([o[FEATURES.index(name)] for o, _ in keep]))
         for name in ("hr_mean", "hrv_mean", "resp_mean", "track_error_px", "wl_overall")}
    for k, name in enumerate(("hr_mean", "hrv_mean", "resp_mean")):  # the observed means are from rest: add it back
        f[name] += float(env.unwrapped.physio.rest[k])
    f["W"] = float(np.mean([w for _, w in keep]))
    rts = [rt for p in perf for rt in p["sysmon_response_times"]]
    f["sysmon_rt"] = float(np.mean(rts))
    f["sysmon_misses"] = sum(p["sysmon_misses"] for p in perf)
    return f


@pytest.fixture(scope="module")
def population():
    """Per condition, per participant block statistics with no automation (9 x 3 blocks)."""
    return {c: [_block_stats(c, pid) for pid in PIDS] for c in ("UL", "NL", "OL")}


def _mean(population, cond, key):
    return float(np.mean([s[key] for s in population[cond]]))


def test_participants_are_drawn_from_their_id():
    assert Participant.draw(3) == Participant.draw(3)
    assert Participant.draw(3) != Participant.draw(4)
    people = [Participant.draw(i) for i in range(400)]
    hr = np.array([p.hr_base for p in people])
    assert 7.0 <= hr.std() <= 11.0  # between-person SD of heart rate
    assert all(p.hrv_gain < 0 for p in people) and all(p.hr_gain >= 0 for p in people)
    assert np.std([p.skill for p in people]) > 0.1 and np.std([p.wl_sensitivity for p in people]) > 0.05


def test_more_load_gives_higher_latent_workload_and_worse_performance(population):
    w = [_mean(population, c, "W") for c in ("UL", "NL", "OL")]
    assert w[0] < w[1] < w[2]
    err = [_mean(population, c, "track_error_px") for c in ("UL", "NL", "OL")]
    assert err[0] < err[1] < err[2]
    # calibrated to the paper's RB row (18.5 / 24.3 / 31.9 px; the simulator's UL is about 20% above); with no automation at all an
    # overload block goes further (about 40 px)
    assert 15.0 <= err[0] <= 25.0 and err[2] <= 45.0
    rt = [_mean(population, c, "sysmon_rt") for c in ("UL", "NL", "OL")]
    # fresh single blocks without automation: slower with load (about 3.6 / 5.4 / 13.7 s). The paper's
    # RB session averages 8.6-17.6 s, with NL slowest: there the vigilance decrement of a 52.5-min
    # session adds to load (tests/envs/matb/test_calibration.py)
    assert rt[0] < rt[1] < rt[2] and 2.0 <= rt[0] <= 11.0 and rt[2] <= 25.0
    assert _mean(population, "OL", "sysmon_misses") > _mean(population, "UL", "sysmon_misses")


def test_physiology_moves_with_workload_within_plausible_ranges(population):
    hr = [_mean(population, c, "hr_mean") for c in ("UL", "NL", "OL")]
    hrv = [_mean(population, c, "hrv_mean") for c in ("UL", "NL", "OL")]
    resp = [_mean(population, c, "resp_mean") for c in ("UL", "NL", "OL")]
    assert hr[0] < hr[1] < hr[2] and hrv[0] > hrv[1] > hrv[2] and resp[0] < resp[1] < resp[2]
    # shared/FACTS.md: HR 78-86 bpm, HRV 45-59, respiration 17-19 (+-1 unit of slack); the calibrated
    # operator left without automation for a whole overload block goes lower in HRV (about 42)
    assert all(77 <= v <= 87 for v in hr) and all(40 <= v <= 60 for v in hrv) and all(16 <= v <= 20 for v in resp)
    # HRV falls more reliably than HR rises: it does so for (nearly) every participant
    drops = sum(ol["hrv_mean"] < ul["hrv_mean"] for ul, ol in zip(population["UL"], population["OL"]))
    assert drops >= 8
    hr_sd = np.std([s["hr_mean"] for s in population["NL"]])
    assert 5.0 <= hr_sd <= 13.0  # between people


def test_workload_estimate_in_the_study_ranges(population):
    wl = {c: _mean(population, c, "wl_overall") for c in ("UL", "NL", "OL")}
    # the study's ranges (UL 18-19, NL 27-34, OL 33-39) hold with the RB agent (test_env); with no
    # automation the calibrated operator's overload estimate goes beyond them: 46.4 here since the fifth
    # calibration (a busy operator lets the tanks drift further, and their deviation adds demand)
    assert 17 <= wl["UL"] <= 21 and 26 <= wl["NL"] <= 34 and 33 <= wl["OL"] <= 48


def test_automation_reduces_latent_workload():
    none = [_block_stats("OL", pid, seconds=300)["W"] for pid in range(3)]
    auto = [_block_stats("OL", pid, policy=lambda obs: 2, seconds=300)["W"] for pid in range(3)]
    assert all(a < n for a, n in zip(auto, none))


def test_physiological_means_are_baseline_corrected_per_participant():
    sim = PhysiologySimulator(Participant.draw(0), np.random.default_rng(0))
    rest = np.stack([np.full(30, 70.0 + k) for k in range(len(SIGNALS))], axis=1)
    sim.push(rest)
    sim.rest = sim.window.mean(axis=0)  # what prime() records
    sim.push(rest[:10] + 5.0)  # 10 s at +5 units: window mean = 70 + k + 5 * 10 / 30
    feats = sim.features().reshape(len(SIGNALS), 3)
    raw = sim.features(corrected=False).reshape(len(SIGNALS), 3)
    for k in range(len(SIGNALS)):
        assert feats[k, 0] == pytest.approx(5.0 / 3.0) and raw[k, 0] == pytest.approx(70.0 + k + 5.0 / 3.0)
        assert feats[k, 1] == pytest.approx(raw[k, 1]) and feats[k, 2] == pytest.approx(raw[k, 2])
    env = MATBEnv(participant=0)
    obs, _ = env.reset(seed=3)
    means = obs[[FEATURES.index(f"{s}_mean") for s in SIGNALS]]
    assert np.allclose(means, 0.0, atol=1e-4)  # the primed window is the baseline itself


def test_window_summary_is_mean_sd_and_least_squares_slope():
    sim = PhysiologySimulator(Participant.draw(0), np.random.default_rng(0))
    t = np.arange(30.0)
    x = np.stack([3.0 + 0.5 * t + (k + 1) * np.sin(t) for k in range(len(SIGNALS))], axis=1)
    sim.push(x[:20])
    sim.push(x[20:])
    feats = sim.features(corrected=False).reshape(len(SIGNALS), 3)
    for k in range(len(SIGNALS)):
        assert feats[k, 0] == pytest.approx(x[:, k].mean())
        assert feats[k, 1] == pytest.approx(x[:, k].std(ddof=1))
        assert feats[k, 2] == pytest.approx(np.polyfit(t, x[:, k], 1)[0])


def _obs(wl, engaged=None, auto=None):
    o = np.zeros(len(FEATURES), dtype=np.float32)
    o[FEATURES.index("wl_overall")] = wl
    if engaged:
        o[FEATURES.index(f"engaged_{engaged}")] = 0.8
    if auto:
        o[FEATURES.index(f"auto_{auto}")] = 1.0
    return o


def test_rule_based_agent_automates_the_farthest_task_when_overloaded():
    assert rule_based_action(_obs(20.0, "tracking")) == 0
    assert rule_based_action(_obs(36.0, "tracking")) == 4  # tracking (top-centre) -> comm (bottom-left)
    assert rule_based_action(_obs(36.0, "comm")) == 2
    assert rule_based_action(_obs(36.0, "sysmon")) == 3  # sysmon (top-left) -> resman (bottom-centre)
    assert rule_based_action(_obs(36.0, "resman")) == 1
    assert rule_based_action(_obs(36.0)) == 2  # engaged with none: tracking
    assert rule_based_action(_obs(31.0, "sysmon")) == 0  # below the threshold
    assert rule_based_action(_obs(31.0, "sysmon", auto="resman")) == 3  # hysteresis keeps it on
    assert rule_based_action(_obs(29.0, "sysmon", auto="resman")) == 0
    with pytest.raises(ValueError, match="feature names"):
        rule_based_action(np.zeros(3))


def _late_nl_sysmon_rt(pid, params=CALIBRATED):
    """Mean sysmon response time in an NL block that starts 30 min into a session (UL before it)."""
    env = MATBEnv(schedule=[("UL", 1800), ("NL", 450)], participant=pid, operator_params=params)
    env.reset(seed=2000 + pid)
    rts, trunc = [], False
    while not trunc:
        _, _, _, trunc, info = env.step(0)
        if info["condition"] == "NL":
            rts += info["performance"]["sysmon_response_times"]
    return float(np.mean(rts))


def test_vigilance_decrement_slows_late_sysmon_responses():
    """Time on task (OperatorParams.vigil_*) slows system monitoring: the same late NL block, same events."""
    with_decrement = [_late_nl_sysmon_rt(pid) for pid in range(4)]
    no_decrement = replace(CALIBRATED, vigil_per_min=0.0, vigil_rt_per_min=0.0)
    without = [_late_nl_sysmon_rt(pid, no_decrement) for pid in range(4)]
    assert np.mean(with_decrement) > 1.3 * np.mean(without), (with_decrement, without)


def _operator_and_tasks(pid=0, seed=5, params=CALIBRATED):
    env = MATBEnv(participant=pid, operator_params=params)
    env.reset(seed=seed)
    u = env.unwrapped
    return u.op, u.sm, u.trk, u.rm, u.cm


def test_the_vigilance_decrement_is_smaller_under_low_workload():
    """OperatorParams.vigil_full_w: the decrement's term scales with W up to vigil_full_w (resource theory)."""
    op, sm, trk, rm, cm = _operator_and_tasks(
        params=replace(CALIBRATED, vigil_per_min=0.06, vigil_power=1.5, vigil_full_w=0.8))
    full = (0.06 * 30.0) ** 1.5  # 30 min on task
    for w, share in ((0.4, 0.5), (0.8, 1.0), (1.1, 1.0)):  # the demand-driven workload (issue 33)
        op.W = op.Wd = w
        op._urgencies(sm, trk, rm, cm, 1800.0, -1)
        assert op.vigil == pytest.approx(1.0 / (1.0 + share * full))
    op.params = replace(op.params, vigil_full_w=0.0)  # off: the decrement of time on task alone
    op.W = op.Wd = 0.4
    op._urgencies(sm, trk, rm, cm, 1800.0, -1)
    assert op.vigil == pytest.approx(1.0 / (1.0 + full))


def _glances(shed, w, n=400):
    """Seconds out of n in which an operator focused on tracking notices tanks A and B far out of range."""
    op, sm, trk, rm, cm = _operator_and_tasks(
        params=replace(CALIBRATED, resman_shed=shed, resman_shed_w0=0.8, resman_shed_w1=1.2))
    rm.level[0] = rm.level[1] = 1200.0
    seen = 0
    for t in range(n):
        op.focus, op.W, op.Wd, op._resman_seen = 1, w, w, 0.0
        op._urgencies(sm, trk, rm, cm, float(t), -1)
        seen += op._resman_seen > 0
    return seen


def test_resource_management_is_shed_in_overload():
    """OperatorParams.resman_shed: glances at the tanks fall as W passes resman_shed_w0, and stop at resman_shed_w1 when 1."""
    base = _glances(0.0, 1.2)
    assert base > 20
    assert _glances(1.0, 1.2) == 0
    assert 0.3 * base < _glances(1.0, 1.0) < 0.8 * base  # halfway from 0.8 to 1.2: about half
    assert _glances(1.0, 0.7) == _glances(0.0, 0.7)  # below W0 nothing is shed


def test_the_operator_answers_once_the_prompts_frequency_is_heard():
    """OperatorParams.comm_heard_s: an own prompt can be answered this long after its onset."""
    op, sm, trk, rm, cm = _operator_and_tasks(params=replace(CALIBRATED, hear=1.0, comm_ready_s=0.0, comm_heard_s=6.0))
    cm.start_prompt(100.0, own=True, radio=1, offset_tenths=55)
    op._hear(cm, 100.0, 0.5)
    assert op._responding and op._ready_at == pytest.approx(106.0)


def test_tracking_turns_urgent_well_inside_a_wide_target_circle():
    """OperatorParams.track_urgent_max_px: the error that makes tracking urgent is scaled by the target
    radius only up to this size, so a 75 px circle (UL) is not left to drift to its edge."""
    op, sm, trk, rm, cm = _operator_and_tasks(params=replace(CALIBRATED, track_urgent=0.4, track_urgent_px=10.0))
    trk.target_proportion, trk.x, trk.y = 0.75, 48.0, 0.0  # radius 75 px, error 48 px

    def urgency(cap):
        op.params = replace(op.params, track_urgent_max_px=cap)
        return op._urgencies(sm, trk, rm, cm, 10.0, -1)[1]

    assert urgency(float("inf")) == pytest.approx(48.0 / 75.0 - 0.4)  # the circle's own size
    assert urgency(40.0) == pytest.approx(48.0 / 40.0 - 0.4)  # capped: 0.8, urgent (> 0.3)
    trk.target_proportion, trk.x = 0.05, 6.0  # radius 5 px: the lower bound track_urgent_px still holds
    assert urgency(40.0) == pytest.approx(6.0 / 10.0 - 0.4)


def test_the_tank_drift_the_operator_lets_pass_is_smallest_at_moderate_workload():
    """OperatorParams.resman_dev(_load, _w0, _under, _wu): a glance at tanks 400 units from 2500 makes
    resman urgent at moderate W, not when the operator is busy (W above _w0) or bored (below _wu)."""
    op, sm, trk, rm, cm = _operator_and_tasks(params=replace(
        CALIBRATED, resman_dev=300.0, resman_dev_load=1000.0, resman_dev_w0=0.8, resman_dev_under=400.0,
        resman_dev_wu=0.5))
    rm.level[0], rm.level[1] = 2100.0, 2500.0  # tank A 400 units low, no pump failed

    def urgency(w):
        op.focus, op.W, op._resman_seen = 2, w, 0.0  # in focus: every second is a look at the tanks
        return op._urgencies(sm, trk, rm, cm, 10.0, -1)[2]

    assert urgency(0.6) == pytest.approx((400.0 - 300.0) / 300.0)  # between the bends: resman_dev alone
    assert urgency(0.9) == pytest.approx((400.0 - 400.0) / 300.0)  # 0.1 above W0 tolerates 100 more
    assert urgency(1.0) == 0.0
    assert urgency(0.3) == pytest.approx((400.0 - 380.0) / 300.0)  # 0.2 below WU tolerates 80 more
    op.params = replace(op.params, resman_dev_under=0.0, resman_dev_load=0.0)
    assert urgency(0.3) == urgency(1.0) == urgency(0.6)  # both off: one criterion at every W


# ---------------------------------------------------------------- automation's costs and the hidden state (issue 33)
def _operator(pid=0, seed=0, **params):
    from rlformulate.envs.matb.operator import Operator
    from rlformulate.envs.matb.randomness import RandomStream
    from rlformulate.envs.matb.tasks import (
        Communications,
        ResourceManagement,
        SystemMonitoring,
        Tracking,
    )

    rs = RandomStream(np.random.default_rng(seed))
    op = Operator(Participant.draw(pid), rs, params=replace(CALIBRATED, **params),
                  drift_rng=np.random.default_rng(seed + 1))
    return op, (SystemMonitoring(rs), Tracking(), ResourceManagement(), Communications(rs))


def test_return_to_manual_delay_grows_with_the_time_automated():
    op, tasks = _operator()
    for t in range(120):  # sysmon automated for 120 s
        op.begin_second(float(t), *tasks, auto=0)
    tasks[0].set_automated(False, 120.0)
    tasks[0].start_failure(4, 120.0)
    op.press_at = None
    for t in range(120, 134):  # back to manual: out of the loop for 2 + 6 * 2 = 14 s
        op.begin_second(float(t), *tasks, auto=-1)
        assert not op.noticed and op._loop_s[0] == pytest.approx(14.0)
        op.press_at = None  # (the env would execute or drop it)
    seen = False
    for t in range(134, 200):  # then the failure is noticed and a press on F5 is scheduled
        op.begin_second(float(t), *tasks, auto=-1)
        if op.press_at is not None and op.press_at[1] == 4:
            seen = True
            break
        op.press_at = None
    assert seen
    assert op._handback_delay(1, 600.0) == pytest.approx(20.0)  # tracking: 2 + 4 * 10, capped at 20 s
    assert op._handback_delay(2, 60.0) == pytest.approx(CALIBRATED.resman_out_of_loop_s)  # resman: its fixed delay
    assert op._handback_delay(3, 600.0) == 0.0  # communications: none
    assert op._handback_delay(1, 5.0) == pytest.approx(2.0 + 4.0 * 5.0 / 60.0)


def test_a_change_of_automation_interrupts_the_operator():
    op, tasks = _operator(track_gain=0.05, auto_switch_s=0.8, auto_switch_w=0.03)
    trk = tasks[1]
    trk.x, trk.y = 30.0, 0.0
    op.begin_second(0.0, *tasks, auto=-1)
    op.focus = 1  # tracking in focus
    w0 = op.Wd
    op.begin_second(1.0, *tasks, auto=2)  # automation on: 0.8 s = four 200 ms joystick updates lost
    assert op.Wd == pytest.approx(w0 + 0.03)
    op.focus = 1
    assert [op.joystick(trk, False) for _ in range(4)] == [(0.0, 0.0)] * 4
    assert op.joystick(trk, False)[0] < 0.0  # then the cursor (30 px right) is steered back


def test_hidden_drift_is_an_ou_process_that_the_agent_does_not_move():
    a, _ = _operator(pid=1, seed=5, drift_sd=0.12)
    b, _ = _operator(pid=1, seed=5, drift_sd=0.12)
    z = np.random.default_rng(6).standard_normal(2)  # the same stream a and b draw from
    k = 1.0 - 1.0 / 240.0
    sd = 0.12 * a.p.drift_scale
    a.end_second((0.0, 0.0, 0.0, 0.0), auto=-1)
    b.end_second((0.5, 0.5, 0.5, 0.5), auto=-1)  # another demand: the drift is the same
    assert a.drift == pytest.approx(sd * np.sqrt(1 - k ** 2) * z[0]) and b.drift == a.drift
    a.end_second((0.0, 0.0, 0.0, 0.0), auto=-1)
    assert a.drift == pytest.approx(k * sd * np.sqrt(1 - k ** 2) * z[0] + sd * np.sqrt(1 - k ** 2) * z[1])
    assert a.W == pytest.approx(max(a.Wd + a.drift, 0.0)) and a.arousal == pytest.approx(a.W - a.bored)


def test_automation_in_underload_builds_boredom_that_decays_in_manual_work():
    op, _ = _operator(pid=2, drift_sd=0.0)
    for _ in range(60):  # a minute with tracking automated and next to no demand
        op.end_second((0.0, 0.0, 0.0, 0.0), auto=1)
    assert op.bored == pytest.approx(0.12 * op.p.boredom)  # bored_per_min 0.12 (eighth calibration)
    for _ in range(180):  # three minutes without automation: decays with tau 480 s
        op.end_second((0.0, 0.0, 0.0, 0.0), auto=-1)
    assert op.bored == pytest.approx(0.12 * op.p.boredom * (1 - 1 / 480) ** 180)
    busy, _ = _operator(pid=2, drift_sd=0.0, bored_w=0.0)  # never underloaded: no boredom
    for _ in range(60):
        busy.end_second((0.0, 0.0, 0.0, 0.0), auto=1)
    assert busy.bored == 0.0
    b = op.bored  # boredom slows: the response-time scale stretches by 1 + bored_slow * boredom
    op.W = 0.2
    assert op._rt_scale() == pytest.approx((1.0 + 1.0 * b) / op.p.skill)
    assert op.arousal == pytest.approx(op.W - b)  # and physiology shows lower arousal


def test_past_the_workload_red_line_seconds_are_lost_to_overload():
    """OperatorParams.overload_*: P(lost second) = min(gain * max(W - red line, 0), max), on its own stream."""
    op, tasks = _operator(seed=3, overload_w=1.2, overload_gain=1.0, overload_max=0.6, drift_sd=0.0)
    for w, p in ((1.0, 0.0), (1.2, 0.0), (1.5, 0.3), (1.6, 0.4), (2.5, 0.6)):  # 1.0 * (W - 1.2), capped at 0.6
        op.W = w
        assert op.overload_p() == pytest.approx(p)
    # the lapse uniforms: a child of the drift stream's seed (seed + 1 in _operator), one per second
    u = np.random.default_rng(np.random.default_rng(4).bit_generator.seed_seq.spawn(1)[0]).random(40)
    trk = tasks[1]
    lost = []
    for t in range(40):
        op.W = 1.5  # p = 0.3
        trk.x, trk.y = 60.0, 0.0
        op.begin_second(float(t), *tasks, auto=-1)
        lost.append(op.lapsed)
        if op.lapsed:
            assert op.joystick(trk, False) == (0.0, 0.0) and not op.acted
    assert lost == [bool(x < 0.3) for x in u]
    assert 0 < sum(lost) < 40
    calm, tasks2 = _operator(seed=3, overload_w=1.2, overload_gain=1.0, drift_sd=0.0)
    for t in range(40):  # below the red line no second is lost
        calm.W = 1.2
        calm.begin_second(float(t), *tasks2, auto=-1)
        assert not calm.lapsed


def test_boredom_shrinks_the_resources_for_tracking_and_the_tanks_too():
    """OperatorParams.bored_all (eighth calibration): underarousal divides tracking's control gain
    (and the chance of a glance at the tanks) by 1 + bored_all * boredom (Young & Stanton 2002).
    Hand-computed: cursor 30 px right, W = 0 (no load term), no motor noise, gain 0.05 x skill;
    boredom 0.25 and bored_all 2 divide it by 1.5, so the deflection is -0.05 * skill * 30 / 1.5."""
    for bored_all, expect_div in ((2.0, 1.5), (0.0, 1.0)):
        op, tasks = _operator(pid=4, track_gain=0.05, track_noise=0.0, track_noise_load=0.0, bored_all=bored_all,
                              auto_switch_s=0.0, drift_sd=0.0)
        trk = tasks[1]
        trk.x, trk.y = 30.0, 0.0
        op.focus, op.W, op.bored = 1, 0.0, 0.25
        jx, jy = op.joystick(trk, False)
        assert jx == pytest.approx(-0.05 * op.p.skill * 30.0 / expect_div) and jy == 0.0
    # the tank glance: resman_glance 1, every other factor 1 (W = 0, no shedding, awake); boredom 0.5 with
    # bored_all 2 halves it, so over many seconds about half of them are glances
    op, tasks = _operator(pid=4, resman_glance=1.0, periph_load=0.0, resman_awake_w=0.0, resman_shed=0.0,
                          bored_all=2.0, drift_sd=0.0)
    sm, trk, rm, cm = tasks
    rm.level[0] = 3500.0  # 1000 units off target: a glance makes resman urgent
    seen = 0
    for t in range(2000):
        op.focus, op.W, op.Wd, op.bored, op._resman_seen = 1, 0.0, 0.5, 0.5, 0.0
        op._urgencies(sm, trk, rm, cm, float(t), -1)
        seen += op._resman_seen > 0
    assert abs(seen / 2000 - 0.5 * op.p.peripheral) < 0.04


def test_drowsiness_is_its_own_ou_process_and_adds_lapses_below_the_red_line():
    """OperatorParams.fatigue_* (ninth calibration): the hidden drowsiness F is an OU process on the
    drift seed's second child stream, not part of W, and adds fatigue_lapse * max(F, 0) to the chance
    of a lost second. Hand-computed: tau 600 s, sd 0.3 x fatigue_scale, so after one second from 0
    F = 0.3 * scale * sqrt(1 - (599/600)^2) * z1; at W 0.5 (below the red line 1.2) F 0.5 with
    fatigue_lapse 0.6 gives p 0.3, F -0.5 gives 0, and F 2 is capped at overload_max 0.6; with
    fatigue_redline 1 instead, F 0.2 moves the red line to 1.0, so W 1.3 loses 0.3 of its seconds."""
    op, _ = _operator(seed=3, fatigue_sd=0.3, fatigue_tau_s=600.0, fatigue_lapse=0.6, drift_sd=0.0)
    z = np.random.default_rng(np.random.default_rng(4).bit_generator.seed_seq.spawn(2)[1]).standard_normal(2)
    w_before = op.W
    op.end_second((0.0, 0.0, 0.0, 0.0), auto=-1)
    f1 = 0.3 * op.p.fatigue_scale * math.sqrt(1.0 - (599.0 / 600.0) ** 2) * z[0]
    assert op.fatigue == pytest.approx(f1)
    assert op.W == pytest.approx(max(w_before + (0.05 - w_before) / 15.0, 0.0))  # W does not carry F
    op.end_second((0.0, 0.0, 0.0, 0.0), auto=-1)
    assert op.fatigue == pytest.approx((599.0 / 600.0) * f1 + 0.3 * op.p.fatigue_scale
                                       * math.sqrt(1.0 - (599.0 / 600.0) ** 2) * z[1])
    for f, p in ((0.5, 0.3), (-0.5, 0.0), (0.0, 0.0), (2.0, 0.6)):
        op.W, op.fatigue = 0.5, f
        assert op.overload_p() == pytest.approx(p)
    op.W, op.fatigue = 1.5, 0.25  # both: 1.0 * 0.3 + 0.6 * 0.25
    assert op.overload_p() == pytest.approx(0.45)
    red, _ = _operator(seed=3, fatigue_redline=1.0, fatigue_lapse=0.0)  # F lowers the red line: 1.2 - 0.2 = 1.0
    red.W, red.fatigue = 1.3, 0.2
    assert red.overload_p() == pytest.approx(0.3)  # 1.0 * (1.3 - 1.0)
    red.fatigue = -0.2  # alert: the red line is 1.4, so nothing is lost at W 1.3
    assert red.overload_p() == 0.0
    off, _ = _operator(seed=3, fatigue_lapse=0.0)
    off.W, off.fatigue = 0.5, 1.0
    assert off.overload_p() == 0.0


def test_physiology_shows_drowsiness_apart_from_workload():
    """physiology.FATIGUE_GAIN: with the same random draws, drowsiness 0.5 moves each sample by half the
    gain (HR -2 bpm, RMSSD +10 ms, posture +4 deg, speech -1 dB; respiration, pitch and noise 0), and
    no drowsiness (None or zeros) gives the samples of before."""
    from rlformulate.envs.matb.physiology import FATIGUE_GAIN, PhysiologySimulator

    person = Participant.draw(7)
    w, audio = np.full(5, 0.6), np.zeros(5)
    plain = PhysiologySimulator(person, np.random.default_rng(1)).generate(w, audio)
    zeros = PhysiologySimulator(person, np.random.default_rng(1)).generate(w, audio, np.zeros(5))
    tired = PhysiologySimulator(person, np.random.default_rng(1)).generate(w, audio, np.full(5, 0.5))
    assert np.array_equal(plain, zeros)
    assert np.allclose(tired - plain, [-2.0, 10.0, 0.0, 4.0, 0.0, -1.0, 0.0])
    assert np.allclose(FATIGUE_GAIN * 0.5, [-2.0, 10.0, 0.0, 4.0, 0.0, -1.0, 0.0])
