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
4. updates the demand-driven part of its latent workload (first order, time constant
   ``tau_s``) toward ``0.05 + 0.8 * sensitivity * sum_k m_k * demand_k``, with
   ``m_k = automated_residual`` for the automated task and 1 otherwise; the latent workload is
   ``W = max(that + H, 0)``.

**Hidden state** (issue 33), which task demand does not drive and only physiology reveals: a
*drift* that is part of the workload, and *boredom*, which lowers arousal. Physiology reads the
operator's arousal, ``W - boredom`` (``arousal``), not W alone: strain raises heart rate and
lowers HRV, underarousal does the opposite while performance falls.

- *drift*: a slow arousal/fatigue fluctuation, an Ornstein-Uhlenbeck process (time constant
  ``drift_tau_s`` = 4 min, stationary sd ``drift_sd`` x the participant's ``drift_scale``),
  drawn from its own random stream so every agent meets the same drift in a session. Slow
  state fluctuations of arousal and fatigue over minutes, independent of the task, are the
  rule in sustained operation (Hancock & Warm 1989, "A dynamic model of stress and sustained
  attention"; Matthews et al. 2002, task-induced state change).
  The drift counts as load: ``W = max(demand-driven part + drift, 0)``, and every performance
  decrement of W applies, so automation is worth more while it is high.
- *boredom*: while a task is automated and the demand-driven workload is below ``bored_w``,
  boredom grows by ``bored_per_min`` x the participant's ``boredom`` per minute (up to
  ``bored_max``) and otherwise decays (``bored_tau_s``): automation in underload shrinks
  the attentional resources the operator brings to the tasks left (malleable attentional
  resources, Young & Stanton 2002; automation-induced complacency and the vigilance cost of
  monitoring automation, Parasuraman, Molloy & Singh 1993). It is a vigilance decrement, not
  load: noticing of sysmon failures divides, and response times (sysmon presses, the comms
  answer) stretch, by ``1 + bored_slow * boredom``; physiology shows lower arousal. The
  shrunken resources serve every task, not only the monitored ones (eighth calibration):
  tracking's control gain and the chance of a glance at the tanks divide by
  ``1 + bored_all * boredom``, and boredom recovers slowly (``bored_tau_s`` = 8 min), so the
  cost is paid when demand comes back (Young & Stanton 2002: attentional capacity shrinks under
  mental underload and is not restored at once when demand rises, which is why underload
  impairs the response to a sudden increase in demand; Warm, Parasuraman & Matthews 2008,
  vigilance requires hard mental work). So automating in underload costs later performance,
  and what automation is worth depends on a state the task features do not show.

*Drowsiness* F (ninth calibration; off: ``fatigue_sd`` 0): an OU process of its own stream (the
drift seed's second child; ``fatigue_tau_s``, sd ``fatigue_sd`` x ``Participant.fatigue_scale``),
not part of W, that adds ``fatigue_lapse * max(F, 0)`` to the lost-second chance and lowers the red
line by ``fatigue_redline * F``: lapses of sustained attention grow with sleepiness and time on task
(Dinges & Powell 1985, the PVT; Van Dongen et al. 2003) and fatigue narrows the zone of
adaptability (Hancock & Warm 1989). Physiology shows it apart from W (``physiology.FATIGUE_GAIN``:
HR down, RMSSD up, Matuz et al. 2021; slump, quieter speech). Tried and not adopted: with the
threshold rules of bench/matb_physio_value.py knowing F is worth nothing (docs/matb-calibration.md).

*Ambient noise* (twelfth calibration; off: ``noise_rate_per_min`` 0): loud episodes in the room, a
two-state process of its own stream (the drift seed's third child): each quiet second a loud
episode begins with probability ``noise_rate_per_min / 60``, and each loud second it ends with
``1 / noise_dur_s``; while it lasts the room is ``noise_db`` louder (``ambient_db``). A prompt whose
onset falls in it is heard with ``noise_hear`` less chance and a heard one slips to a wrong
frequency with ``noise_slip`` more: noise masks speech and degrades auditory and communication
tasks most (Szalma & Hancock 2011, meta-analysis, Psychological Bulletin 137:682). Neither the task
state nor the demand shows it; the microphone does (``physiology``: the noise channel, and speech
intensity through the Lombard effect, Lane & Tranel 1971). So whether to automate *communications*
depends on a state that only the physio group reveals.

Individual workload sensitivity (``Participant.wl_sensitivity``, log-normal, sd 0.2; 0.15 before
issue 33) scales
the demand-driven part: the same task state loads people differently, which physiology shows
and task features do not.

**Overload beyond the red line** (issue 33): above a workload ``overload_w`` the operator's
resources are exhausted and performance does not degrade gracefully but breaks down: each
second is *lost* (no key press is scheduled, no pump toggled, no radio action, no joystick
input; perception and the focus go on) with probability
``min(overload_gain * max(W - overload_w, 0), overload_max)``. Beyond the zone of adaptability
performance collapses (Hancock & Warm 1989, the extended-U); once demand exceeds the resources
available, performance falls steeply rather than linearly (Wickens 2008, multiple resources and
mental workload; Grier et al. 2008, "The red-line of workload"; Young, Brookhuis, Wickens &
Hancock 2015). This is why adaptive automation is invoked at high workload (Parasuraman,
Sheridan & Wickens 2000) and why, without automation, overload is costly. Because the hidden
drift is part of W, whether the operator is past the red line is partly visible only in
physiology, which is why psychophysiological triggers of adaptive automation were built
(Byrne & Parasuraman 1996; Prinzel, Freeman, Scerbo, Mikulka & Pope 2000, on MATB). The lapse
draws come from their own stream, split from the drift's, so every agent meets the same
uniforms in a session and the operator's other draws are those of the code before.

**Automation's costs to the operator** (issue 33):

- *return to manual* (out of the loop): when automation hands a task back after ``d``
  minutes, the operator stays out of it for ``min(b + k * d, ool_max_s)`` seconds, ``k`` per task
  (``sysmon_ool_s_per_min``: failures are not noticed; ``tracking_ool_s_per_min``: the cursor
  is not controlled; for both a re-acquisition time ``b = ool_base_s`` however short the
  automation was); resource management keeps its calibrated fixed delay
  ``resman_out_of_loop_s``; communications has none (answers are cued by audio). The decrement
  grows with time out of the loop: Endsley & Kiris 1995 (out-of-the-loop performance problem,
  slower and worse return to manual after automation); Parasuraman, Mouloua & Molloy 1996
  (MATB engine-monitoring detection after automated periods); Kaber & Endsley 2004 (manual
  control after adaptive automation in a dynamic control task); Manzey, Reichenbach &
  Onnasch 2012 (return-to-manual decrement after automated process control).
- *a cost per switch*: each change of automation interrupts the operator for
  ``auto_switch_s`` (presses and joystick wait) and adds ``auto_switch_w`` to the workload:
  reorienting to a mode change (Sarter & Woods 1995, mode awareness; task-switch costs,
  Monsell 2003); the paper analyses the rate of change of actions for this reason. The eighth
  calibration set them to 1.0 s and 0 (before 1.5 s and 0.05): with 1.5 s the paper's RB,
  which changes its automation in about two of three decisions in overload, lost a fifth of
  each overload block to interruptions, so its sysmon misses in NL ran 42-49 % above the
  paper's and "always automate sysmon" beat it in discounted return; Monsell's switch costs
  are a few hundred ms, so 1 s with reorientation is still generous.

Performance degrades with ``W``: response times stretch by ``1 + rt_load * max(W - 0.3, 0)``,
peripheral noticing drops, control gain falls and motor noise grows, and slips (false alarms,
wrong frequencies, answering another callsign) become likelier. A second with no key press,
toggle, radio action or joystick deflection is *idle*.

The constants named here are the fields of an ``OperatorParams`` record (``operator_params``),
passed in as ``Operator(..., params=...)``; its defaults, ``CALIBRATED``, were fitted in eight
calibrations against the paper's RB row (issue 19; the sixth after issue 33's mechanisms, the seventh
adding overload beyond the red line, the eighth boredom for every task and a cheaper switch);
docs/matb-calibration.md gives each changed constant's values and why.
"""

from __future__ import annotations

import math

import numpy as np

from rlformulate.envs.matb.operator_params import CALIBRATED, OperatorParams
from rlformulate.envs.matb.participant import TASKS, Participant, task_demand
from rlformulate.envs.matb.randomness import RandomStream
from rlformulate.envs.matb.tasks import (
    Communications,
    ResourceManagement,
    SystemMonitoring,
    Tracking,
)

__all__ = ["TASKS", "Operator", "Participant", "task_demand"]



class Operator:
    """The simulated operator; the env calls ``begin_second``, ``joystick`` and ``end_second``.

    ``params`` holds the calibration constants (``OperatorParams``; default ``CALIBRATED``).
    """

    def __init__(self, person: Participant, rng: RandomStream, w0: float = 0.1, *,
                 params: OperatorParams = CALIBRATED, drift_rng: np.random.Generator | None = None):
        self.p = person
        self.params = params  # the calibration constants (``operator_params``)
        self.rng = rng
        # the hidden drift's own stream (default: from the participant), apart from ``rng`` so it
        # does not depend on what the agent does
        self._drift_rng = drift_rng if drift_rng is not None else np.random.default_rng([person.pid, 0xD21F])
        # the overload lapses' uniforms: a child of the drift's seed (its state is untouched)
        self._lapse_rng = np.random.default_rng(self._drift_rng.bit_generator.seed_seq.spawn(1)[0])
        self._fatigue_rng = np.random.default_rng(self._drift_rng.bit_generator.seed_seq.spawn(1)[0])  # child 1
        self._noise_rng = np.random.default_rng(self._drift_rng.bit_generator.seed_seq.spawn(1)[0])  # child 2
        self.ambient_db = 0.0  # the room's noise above its own level (twelfth calibration): masks the comms audio
        self.fatigue = 0.0  # the hidden drowsiness F (ninth calibration): lapses, seen in HRV and posture
        self.lapsed = False  # the last second was lost to overload
        self.W = self.Wd = w0  # latent workload, and its demand-driven part
        self.drift = self.bored = 0.0  # the hidden state H = drift + bored
        self._auto_start = 0.0
        self._interrupt_left = 0  # 200 ms joystick updates still interrupted by an automation change
        self._trk_out = False  # tracking is out of the loop this second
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
        c = self.params
        return (1.0 + c.rt_load * max(self.W - 0.3, 0.0)) * (1.0 + c.bored_slow * self.bored) / self.p.skill

    def _urgencies(self, sm, trk, rm, cm, t, auto) -> list[float]:
        c = self.params
        u = self.rng.uniform
        load = min(self.W, 1.2)
        periph = self.p.peripheral * (1.0 - c.periph_load * load)
        seen = self.p.peripheral * max(1.0 - c.sysmon_load * load, 0.0)
        decrement = (c.vigil_per_min * t / 60.0) ** c.vigil_power
        if c.vigil_full_w > 0:
            decrement *= min(self.Wd / c.vigil_full_w, 1.0)  # the demand it is sustained under
        self.vigil = 1.0 / ((1.0 + decrement) * (1.0 + c.bored_slow * self.bored))
        seen *= self.vigil
        for g in sm.failing:
            if g not in self.noticed:
                p = (c.notice_focus * self.vigil if self.focus == 0
                     else seen * (c.notice_light if g >= 4 else c.notice_scale))
                if u() < p:
                    self.noticed.add(g)
        self.noticed &= set(sm.failing)
        awake = min(self.Wd / c.resman_awake_w, 1.0) if c.resman_awake_w > 0 else 1.0  # underload: drowsy
        shed = 1.0 - c.resman_shed * min(max((load - c.resman_shed_w0) / (c.resman_shed_w1 - c.resman_shed_w0), 0.0), 1.0)
        flat = 1.0 + c.bored_all * self.bored  # underarousal shrinks the resources for every task
        if self.focus == 2 or u() < c.resman_glance * periph * awake * shed / flat:  # a glance at the tanks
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
                if k == 0:
                    self.noticed.clear()  # the gauges are not looked at
        self._trk_out = t - self._handback[1] < self._loop_s[1]
        return urg

    @property
    def H(self) -> float:
        """The hidden operator state: drift plus boredom (latent-workload units)."""
        return self.drift + self.bored

    @property
    def arousal(self) -> float:
        """What physiology reads: the latent workload less boredom's de-arousal."""
        return self.W - self.bored

    def _handback_delay(self, task: int, automated_s: float) -> float:
        """How long the operator stays out of ``task`` after ``automated_s`` of automation."""
        c = self.params
        per_min = (c.sysmon_ool_s_per_min, c.tracking_ool_s_per_min, c.resman_ool_s_per_min, 0.0)[task]
        fixed = c.out_of_loop_s if task != 2 else max(c.out_of_loop_s, c.resman_out_of_loop_s)
        base = c.ool_base_s if task in (0, 1) else 0.0
        return max(fixed, min(base + per_min * automated_s / 60.0, c.ool_max_s))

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
        loud = self.ambient_db > 0.0  # ambient noise masks the audio
        if own:
            if u() >= c.hear - c.hear_load * load - (c.noise_hear if loud else 0.0):  # not heard
                self._responding = False
                return
            radio, target = cm.prompt[1], cm.prompt[2]
            if u() < c.slip + c.slip_load * max(self.W - 0.5, 0.0) + (c.noise_slip if loud else 0.0):  # a wrong frequency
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
        c = self.params
        interrupt = 0.0
        if auto != self._auto_prev:  # a change of automation: the operator is interrupted
            if self._auto_prev >= 0:
                self._handback[self._auto_prev] = t
                self._loop_s[self._auto_prev] = self._handback_delay(self._auto_prev, t - self._auto_start)
            self._auto_start = t
            interrupt = c.auto_switch_s
            self._interrupt_left = round(interrupt / 0.2)
            self.Wd += c.auto_switch_w
            self.W = max(self.Wd + self.drift, 0.0)
        self._auto_prev = auto
        urg = self._urgencies(sm, trk, rm, cm, t, auto)
        focus = self._choose_focus(urg, auto == 1)
        start = t + max(0.0 if focus == self.focus else c.switch_s, interrupt)
        self.dwell = self.dwell + 1 if focus == self.focus else 0
        self.focus = focus
        self.lapsed = float(self._lapse_rng.random()) < self.overload_p()
        if self.lapsed:  # past the red line: this second is lost
            return
        if focus == 0:
            self._act_sysmon(t, start, sm)
        elif focus == 2:
            self._act_resman(rm)
        elif focus == 3:
            self._act_comm(t, start, cm)

    def overload_p(self) -> float:
        """The chance that the coming second is lost: to overload (at the current W) or to drowsiness."""
        c = self.params
        red_line = c.overload_w - c.fatigue_redline * self.fatigue  # drowsiness narrows the zone of adaptability
        return min(c.overload_gain * max(self.W - red_line, 0.0) + c.fatigue_lapse * max(self.fatigue, 0.0),
                   c.overload_max)

    def _act_sysmon(self, t: float, start: float, sm: SystemMonitoring) -> None:
        c = self.params
        if self.press_at is not None:
            return
        if self.noticed:
            g = min(self.noticed, key=lambda k: sm.onset[k])
            load = 1.0 + c.sysmon_rt_load * max(self.W - 0.3, 0.0)
            scale = load * (1.0 + c.vigil_rt_per_min * t / 60.0) * (1.0 + c.bored_slow * self.bored) / self.p.skill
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
        if self._interrupt_left > 0:
            self._interrupt_left -= 1
            return 0.0, 0.0
        if tracking_automated or self.focus == -1 or self._trk_out or self.lapsed:
            return 0.0, 0.0
        c = self.params
        gain = c.track_gain * self.p.skill / (1.0 + c.track_gain_load * max(self.W - c.track_w0, 0.0))
        gain /= 1.0 + c.bored_all * self.bored  # underarousal: the malleable resources shrink for tracking too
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
        c = self.params
        total = sum(d * (c.automated_residual if k == auto else 1.0) for k, d in enumerate(demand))
        target = 0.05 + 0.8 * self.p.wl_sensitivity * total
        self.Wd += (target - self.Wd) / c.tau_s
        a = 1.0 / c.drift_tau_s  # OU: exact one-second update with stationary sd drift_sd * drift_scale
        sd = c.drift_sd * self.p.drift_scale
        self.drift = (1.0 - a) * self.drift + sd * math.sqrt(1.0 - (1.0 - a) ** 2) * float(self._drift_rng.standard_normal())
        a = 1.0 / c.fatigue_tau_s  # drowsiness: an OU process of its own, sd fatigue_sd x fatigue_scale
        sd = c.fatigue_sd * self.p.fatigue_scale
        self.fatigue = (1.0 - a) * self.fatigue + sd * math.sqrt(1.0 - (1.0 - a) ** 2) * float(
            self._fatigue_rng.standard_normal())
        if c.noise_rate_per_min > 0.0:  # ambient noise: a loud episode begins or ends
            u = float(self._noise_rng.random())
            if self.ambient_db > 0.0:
                self.ambient_db = 0.0 if u < 1.0 / c.noise_dur_s else self.ambient_db
            elif u < c.noise_rate_per_min / 60.0:
                self.ambient_db = c.noise_db
        if auto >= 0 and self.Wd < c.bored_w:
            self.bored = min(self.bored + c.bored_per_min * self.p.boredom / 60.0, c.bored_max)
        else:
            self.bored -= self.bored / c.bored_tau_s
        self.W = max(self.Wd + self.drift, 0.0)
        return not (self.acted or self.moved)
