"""A simulated MATB-II operator: traits, limited attention, latent workload, performance.

Each simulated second the operator

1. perceives the tasks (failures are noticed with a probability that is high for the task in
   focus and lower, and falling with workload, for the others; an own-callsign prompt is heard
   with probability ``hear``);
2. keeps or moves its single focus among the four tasks by urgency, or, when nothing is urgent,
   looks over the gauges (``scan_sysmon``), rests (``focus = -1``) or tracks; a switch costs
   ``switch_s``;
3. acts on the focused task: system-monitoring key presses after a log-normal response time,
   pump toggles (two per second at most), the radio/frequency/confirm sequence of a prompt,
   and joystick control of tracking (full gain in focus, a peripheral gain otherwise);
4. updates its latent workload ``W`` (first order, time constant ``tau_s``) toward
   ``0.05 + sensitivity * sum_k m_k * demand_k``, with ``m_k = automated_residual`` for the
   automated task and 1 otherwise.

Performance degrades with ``W``: response times stretch by ``1 + rt_load * max(W - 0.3, 0)``,
peripheral noticing drops, control gain falls and motor noise grows, and slips (false alarms,
wrong frequencies, answering another callsign) become likelier. A second with no key press,
toggle, radio action or joystick deflection is *idle*.

The constants named here are the fields of an ``OperatorParams`` record (``operator_params``),
passed in as ``Operator(..., params=...)``; its defaults, ``CALIBRATED``, were fitted in five
calibrations against the paper's RB row (issue 19); docs/matb-calibration.md gives each changed
constant's values and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rlformulate.envs.matb.operator_params import CALIBRATED, OperatorParams
from rlformulate.envs.matb.randomness import RandomStream
from rlformulate.envs.matb.tasks import (
    Communications,
    ResourceManagement,
    SystemMonitoring,
    Tracking,
)

__all__ = ["TASKS", "Operator", "Participant", "task_demand"]

#: Task order used by actions (1 + index), engagement features and demands.
TASKS: tuple[str, ...] = ("sysmon", "tracking", "resman", "comm")


@dataclass(frozen=True)
class Participant:
    """Individual differences of one simulated participant (drawn from its id alone).

    Physiological numbers follow shared/FACTS.md: heart rate 78-86 bpm with 7-11 bpm between
    people, RMSSD 45-59 ms falling with workload (more reliably than heart rate rises),
    respiration 17-19 breaths/min; gains are per unit of latent workload.
    """

    pid: int
    skill: float  # 1 = average: control gain and response speed
    wl_sensitivity: float  # multiplies task demand in the latent workload
    rest_tendency: float  # chance per free second to rest rather than track
    peripheral: float  # chance per second to notice a light failure outside the focus
    hr_base: float  # bpm
    hr_gain: float  # bpm per unit W (some people ~0)
    hrv_base: float  # RMSSD, ms
    hrv_gain: float  # ms per unit W (negative)
    resp_base: float  # breaths/min
    resp_gain: float
    posture_base: float  # forward trunk inclination, degrees
    posture_gain: float
    pitch_base: float  # speech F0, Hz
    pitch_gain: float
    intensity_base: float  # speech intensity, dB
    intensity_gain: float
    noise_base: float  # ambient noise at the microphone, dB(A)

    @classmethod
    def draw(cls, pid: int) -> Participant:
        r = np.random.default_rng([int(pid), 0x4D415442])
        n = r.normal
        return cls(
            pid=int(pid),
            skill=float(np.clip(n(1.0, 0.15), 0.6, 1.4)),
            wl_sensitivity=float(np.clip(math.exp(n(0.0, 0.15)), 0.7, 1.4)),
            rest_tendency=float(r.uniform(0.05, 0.3)),
            peripheral=float(np.clip(n(0.55, 0.1), 0.3, 0.8)),
            hr_base=float(n(78.0, 9.0)),
            hr_gain=float(max(n(7.0, 3.0), 0.0)),
            hrv_base=float(max(n(65.0, 12.0), 25.0)),
            hrv_gain=float(min(n(-20.0, 5.0), -5.0)),
            resp_base=float(n(16.3, 1.5)),
            resp_gain=float(max(n(2.5, 0.8), 0.3)),
            posture_base=float(n(8.0, 4.0)),
            posture_gain=float(n(3.0, 1.5)),
            pitch_base=float((120.0 if r.uniform() < 0.5 else 210.0) + n(0.0, 15.0)),
            pitch_gain=float(max(n(10.0, 4.0), 0.0)),
            intensity_base=float(n(62.0, 3.0)),
            intensity_gain=float(max(n(2.0, 1.0), 0.0)),
            noise_base=float(n(45.0, 2.0)),
        )


def task_demand(
    sysmon: SystemMonitoring, tracking: Tracking, resman: ResourceManagement, comm: Communications, t: float
) -> tuple[float, float, float, float]:
    """Momentary demand of each task (before automation), in latent-workload units."""
    d_sys = 0.08 + 0.18 * len(sysmon.failing)
    err = min(tracking.error_px / (0.5 * tracking.half_size_px), 1.0)
    d_trk = 0.10 + 0.25 * (1.0 - tracking.target_proportion) + 0.15 * err
    dev = min((resman.out_of_range(0) + resman.out_of_range(1)) / 500.0, 1.0)
    failed = sum(1 for s in resman.pump if s < 0)
    d_res = 0.05 + 0.20 * resman.leak_per_min / 1200.0 + 0.15 * dev + 0.05 * failed
    busy = comm.prompt is not None or comm.audio_playing(t)
    d_com = 0.02 + 0.30 * busy
    return d_sys, d_trk, d_res, d_com


class Operator:
    """The simulated operator; the env calls ``begin_second``, ``joystick`` and ``end_second``.

    ``params`` holds the calibration constants (``OperatorParams``; default ``CALIBRATED``).
    """

    def __init__(self, person: Participant, rng: RandomStream, w0: float = 0.1, *,
                 params: OperatorParams = CALIBRATED):
        self.p = person
        self.params = params  # the calibration constants (``operator_params``)
        self.rng = rng
        self.W = w0
        self.focus = -1
        self.dwell = 0
        self.noticed: set[int] = set()
        self.press_at: tuple[float, int] | None = None  # (time, gauge)
        self._prompt_seen: float | None = None  # onset of the prompt already judged
        self._responding = False  # an answer (own or mistaken) is under way
        self._own = False
        self._ready_at = 0.0
        self._resman_seen = 0.0  # resman urgency at the last glance
        self._answer: tuple[int, int] | None = None  # (radio, frequency) the operator aims at
        self._select_left = 0.0
        self.acted = False
        self.moved = False
        self._auto_prev = -1
        self._handback = [-math.inf] * 4  # when automation last returned each task to the operator
        self._loop_s = [params.out_of_loop_s] * 4  # how long the operator stays out of each returned task
        self._loop_s[TASKS.index("resman")] = max(params.out_of_loop_s, params.resman_out_of_loop_s)
        self.vigil = 1.0  # the vigilance factor of the last second (vigil_per_min)

    # ------------------------------------------------------------------ perception & focus
    def _rt_scale(self) -> float:
        return (1.0 + self.params.rt_load * max(self.W - 0.3, 0.0)) / self.p.skill

    def _urgencies(self, sm, trk, rm, cm, t, auto) -> list[float]:
        c = self.params
        u = self.rng.uniform
        load = min(self.W, 1.2)
        periph = self.p.peripheral * (1.0 - c.periph_load * load)
        seen = self.p.peripheral * max(1.0 - c.sysmon_load * load, 0.0)
        decrement = (c.vigil_per_min * t / 60.0) ** c.vigil_power
        if c.vigil_full_w > 0:
            decrement *= min(self.W / c.vigil_full_w, 1.0)
        self.vigil = 1.0 / (1.0 + decrement)
        seen *= self.vigil
        for g in sm.failing:
            if g not in self.noticed:
                p = (c.notice_focus * self.vigil if self.focus == 0
                     else seen * (c.notice_light if g >= 4 else c.notice_scale))
                if u() < p:
                    self.noticed.add(g)
        self.noticed &= set(sm.failing)
        awake = min(self.W / c.resman_awake_w, 1.0) if c.resman_awake_w > 0 else 1.0  # underload: drowsy
        shed = 1.0 - c.resman_shed * min(max((load - c.resman_shed_w0) / (c.resman_shed_w1 - c.resman_shed_w0), 0.0), 1.0)
        if self.focus == 2 or u() < c.resman_glance * periph * awake * shed:  # a glance at the tanks
            dev = max(abs(rm.level[0] - 2500.0), abs(rm.level[1] - 2500.0))
            self._resman_seen = max((dev - self._tank_tolerance(load)) / 300.0, 0.0) + 0.3 * any(s < 0 for s in rm.pump)
        urg = [
            1.0 * len(self.noticed),
            max(trk.error_px / self._track_scale(trk) - c.track_urgent, 0.0),
            self._resman_seen,
            0.0,
        ]
        if cm.prompt is not None or cm.audio_playing(t):
            self._hear(cm, t, load)
        if self._responding and t >= self._ready_at:
            urg[3] = c.comm_urgency
        if auto >= 0:
            urg[auto] = 0.0
        for k, since in enumerate(self._handback):  # out of the loop: not yet back on a returned task
            if t - since < self._loop_s[k]:
                urg[k] = 0.0
        return urg

    def _tank_tolerance(self, load: float) -> float:
        """The tank deviation (units from 2500) the operator lets pass unattended at workload ``load``."""
        c = self.params
        over = c.resman_dev_load * max(load - c.resman_dev_w0, 0.0)
        under = c.resman_dev_under * max(c.resman_dev_wu - load, 0.0)
        return c.resman_dev + over + under

    def _track_scale(self, trk: Tracking) -> float:
        """The error (px) against which tracking's urgency is judged: the target radius, bounded."""
        return min(max(trk.target_radius_px, self.params.track_urgent_px), self.params.track_urgent_max_px)

    def _hear(self, cm: Communications, t: float, load: float) -> None:
        """Judges each prompt once, at its onset: heard as own, missed, or mistaken as own."""
        c = self.params
        onset = cm.audio_until - cm.AUDIO_S
        if self._prompt_seen == onset:
            return
        self._prompt_seen = onset
        own = cm.prompt is not None and cm.prompt[0] == onset
        u = self.rng.uniform
        if own:
            if u() >= c.hear - c.hear_load * load:  # not heard
                self._responding = False
                return
            radio, target = cm.prompt[1], cm.prompt[2]
            if u() < c.slip + c.slip_load * max(self.W - 0.5, 0.0):  # slip: a wrong frequency
                target += (self.rng.integer(5) + 1) * (1 if u() < 0.5 else -1)
        elif u() < 0.02 + 0.06 * load:  # answers another callsign
            radio = self.rng.integer(4)
            target = cm.freq[radio] + 50
        else:
            return
        self._responding, self._own = True, own
        self._answer = (radio, min(max(target, cm.F_MIN), cm.F_MAX))
        self._select_left = 0.6 * self._rt_scale()
        self._ready_at = onset + c.comm_heard_s + c.comm_ready_s * self._rt_scale()  # the instruction heard

    def _choose_focus(self, urg: list[float], tracking_automated: bool) -> int:
        if self.press_at is not None and self.focus == 0:
            return 0
        if self._responding and self.focus == 3:
            return 3
        u = self.rng.uniform
        if self.focus >= 0 and urg[self.focus] > 0.3 and self.dwell < 8 and u() < 0.6:
            return self.focus
        weights = [min(x, 4.0) ** 1.5 if x > 0.3 else 0.0 for x in urg]
        total = sum(weights)
        if total > 0.0:
            pick, acc = u() * total, 0.0
            for k, w in enumerate(weights):
                acc += w
                if pick < acc:
                    return k
            return max(range(4), key=lambda k: weights[k])
        if u() < self.params.scan_sysmon * self.vigil:  # nothing urgent: a look over the gauges
            return 0
        if u() < self.p.rest_tendency or tracking_automated:
            return -1
        return 1

    # ------------------------------------------------------------------ a simulated second
    def begin_second(self, t: float, sm, trk, rm, cm, auto: int) -> None:
        """Perceives, picks the focus and acts on it for the second ``[t, t+1)``.

        ``auto`` is the automated task's index (``-1`` for none). System-monitoring presses are
        only scheduled here (``press_at``); the env executes them inside the 200 ms updates.
        """
        self.acted = self.moved = False
        if auto != self._auto_prev and self._auto_prev >= 0:
            self._handback[self._auto_prev] = t
        self._auto_prev = auto
        urg = self._urgencies(sm, trk, rm, cm, t, auto)
        focus = self._choose_focus(urg, auto == 1)
        start = t if focus == self.focus else t + self.params.switch_s
        self.dwell = self.dwell + 1 if focus == self.focus else 0
        self.focus = focus
        if focus == 0:
            self._act_sysmon(t, start, sm)
        elif focus == 2:
            self._act_resman(rm)
        elif focus == 3:
            self._act_comm(t, start, cm)

    def _act_sysmon(self, t: float, start: float, sm: SystemMonitoring) -> None:
        c = self.params
        if self.press_at is not None:
            return
        if self.noticed:
            g = min(self.noticed, key=lambda k: sm.onset[k])
            load = 1.0 + c.sysmon_rt_load * max(self.W - 0.3, 0.0)
            scale = load * (1.0 + c.vigil_rt_per_min * t / 60.0) / self.p.skill
            rt = self.rng.lognormal(c.sysmon_rt_s * scale, c.sysmon_rt_sigma)
            self.press_at = (start + rt, g)
            self.noticed.discard(g)
        elif self.rng.uniform() < 0.01 + 0.05 * max(self.W - 0.5, 0.0):  # false alarm
            self.press_at = (start + 0.5, self.rng.integer(6))

    def due_press(self, now: float) -> int | None:
        """The gauge whose key the operator presses at or before ``now``, if any."""
        if self.press_at is not None and self.press_at[0] <= now + 1e-9:
            g = self.press_at[1]
            self.press_at = None
            self.acted = True
            return g
        return None

    def _act_resman(self, rm: ResourceManagement) -> None:
        band = self.params.resman_band + 150.0 * (1.0 - self.p.skill) + 100.0 * max(self.W - 0.5, 0.0)
        toggles = 0
        for p, s in rm.desired_pumps(band).items():
            if toggles < 2 and rm.pump[p] >= 0 and rm.pump[p] != s:
                rm.toggle(p)
                toggles += 1
        self.acted |= toggles > 0

    def _act_comm(self, t: float, start: float, cm: Communications) -> None:
        c = self.params
        if not self._responding or self._answer is None or t < self._ready_at:
            return
        if self._own and cm.prompt is None:  # timed out: give up
            self._responding, self._answer = False, None
            return
        budget = t + 1.0 - start
        radio, target = self._answer
        if self._select_left > 0:
            used = min(budget, self._select_left)
            self._select_left -= used
            budget -= used
            if self._select_left <= 0:
                cm.select(radio)
            self.acted = True
        if budget <= 0 or self._select_left > 0:
            return
        gap = target - cm.freq[radio]
        step = int(c.tune_tenths_per_s * budget * self.p.skill / (1.0 + c.tune_load * max(self.W - 0.5, 0.0)))
        if gap != 0:
            cm.tune(max(-step, min(step, gap)))
            self.acted = True
        elif budget > 0.3:
            cm.confirm(t + 1.0 - budget + 0.3)
            self._responding = False
            self._answer = None
            self.acted = True

    def joystick(self, trk: Tracking, tracking_automated: bool) -> tuple[float, float]:
        """Joystick deflection for the next 200 ms, from the cursor seen now."""
        if tracking_automated or self.focus == -1:
            return 0.0, 0.0
        c = self.params
        gain = c.track_gain * self.p.skill / (1.0 + c.track_gain_load * max(self.W - c.track_w0, 0.0))
        if self.focus != 1:
            gain *= c.track_periph
        x, y = trk.x, trk.y
        if x * x + y * y < c.deadband_px ** 2:
            return 0.0, 0.0
        noise = c.track_noise + c.track_noise_load * min(self.W, 1.2)
        jx = min(max(-gain * x + self.rng.normal(0.0, noise), -1.0), 1.0)
        jy = min(max(-gain * y + self.rng.normal(0.0, noise), -1.0), 1.0)
        self.moved = True
        return jx, jy

    def end_second(self, demand: tuple[float, float, float, float], auto: int) -> bool:
        """Latent-workload update over the second; returns whether the second was idle."""
        total = sum(d * (self.params.automated_residual if k == auto else 1.0) for k, d in enumerate(demand))
        target = 0.05 + 0.8 * self.p.wl_sensitivity * total
        self.W += (target - self.W) / self.params.tau_s
        return not (self.acted or self.moved)
