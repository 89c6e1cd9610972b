"""The four MATB-II tasks, stepping in simulated time at their own update rates.

Parameters are OpenMATB's plugin defaults (Cegarra et al. 2020; shared/FACTS.md "MATB-II task
parameters"). Each task is a plain class; ``update(t)`` advances it by one of its own updates
ending at simulated time ``t`` (s). Operator inputs (``press``, joystick, ``toggle``, ``select``/
``tune``/``confirm``) and automation (``automated = True``) act between updates.
"""

from __future__ import annotations

import math
from typing import ClassVar

from rlformulate.envs.matb.randomness import RandomStream

__all__ = ["Communications", "ResourceManagement", "SystemMonitoring", "Tracking"]

_EPS = 1e-6


class SystemMonitoring:
    """Four scales (F1-F4, 11 positions) and two lights (F5 normally on, F6 normally off).

    Every 200 ms each pointer moves +-1 inside its zone (reflecting at the zone's ends); the
    normal zone is positions 3-7, a failure moves the pointer into 0-2 or 8-10 (side drawn at
    random). A light failure flips the light. A failure the operator does not fix within
    ``TIMEOUT_S`` (30 s) times out as a *miss*; pressing a gauge's key with no failure on it is a
    *false alarm*. OpenMATB's default timeout is 10 s, but the paper's RB response times average
    8.6-17.6 s per condition (table "Individual task performance"), which a 10 s timeout cannot
    produce; the first calibration set 18 s, the second 30 s, which NL's mean of 13-17.6 s with
    about 15 % failures needs (docs/matb-calibration.md). The schedule still spaces
    failures by OpenMATB's 11 s slots, so a failure scheduled on a gauge that is still failing is
    ignored (``start_failure`` returns False).

    Automation follows OpenMATB's ``sysmon`` plugin (``automaticsolver``): the solver is armed
    *at a failure's onset*. A failure that starts while the task is automated gets a 1 s timer
    (``automaticsolverdelay``) instead of the alert timeout; when that timer runs out the failure
    ends, fixed by automation if the task is still automated, otherwise as a miss (OpenMATB's
    negative feedback). A failure already pending when automation is switched on keeps its full
    timeout: automation does not clear it. While the task is automated its keys do not respond
    (OpenMATB's ``can_receive_keys = not automaticsolver``): a press is ignored, neither a hit
    nor a false alarm. Remaining difference: OpenMATB logs a pending failure that times out while
    the solver is on as a HIT with the timeout as response time (its feedback type is positive
    whenever the solver is on); here it is a miss, because nothing fixed it.
    Gauges are indexed 0-3 (scales F1-F4) and 4-5 (lights F5, F6).
    """

    UPDATE_S = 0.2
    TIMEOUT_S = 30.0  # calibrated (OpenMATB: 10 s); see the class docstring
    AUTO_DELAY_S = 1.0
    N_POSITIONS = 11
    ZONES: ClassVar[dict[int, tuple[int, int]]] = {0: (3, 7), 1: (0, 2), -1: (8, 10)}  # OpenMATB's zones
    LIGHT_DEFAULT = (True, False)
    GAUGES = ("F1", "F2", "F3", "F4", "F5", "F6")

    def __init__(self, rng: RandomStream):
        self.rng = rng
        self.pos, self.zone, self.light_on = [5, 5, 5, 5], [0, 0, 0, 0], list(self.LIGHT_DEFAULT)
        self.onset: list[float | None] = [None] * 6
        self.armed = [False] * 6  # the failure began while automated: the 1 s solver timer runs
        self.automated = False
        self.reset_counters()

    def reset_counters(self) -> None:
        """Zeroes the event counters (the env does at each decision step): operator ``hits``,
        automation ``auto_fixes``, timed-out ``misses``, ``false_alarms``, hit response times (s)
        and automation's fix times (s from onset), and ``resolved``: ``(onset, outcome, s from
        onset)`` of each failure ended, outcome ``"hit"``, ``"auto"`` or ``"miss"``."""
        self.hits = self.auto_fixes = self.misses = self.false_alarms = 0
        self.response_times: list[float] = []
        self.auto_response_times: list[float] = []
        self.resolved: list[tuple[float, str, float]] = []

    def set_automated(self, on: bool, t: float) -> None:
        """Switches the automatic solver; it acts only on failures that start while it is on."""
        self.automated = bool(on)

    def start_failure(self, gauge: int, t: float, side: int | None = None) -> bool:
        """Starts a failure on ``gauge``; ignored (False) if it is already failing."""
        if self.onset[gauge] is not None:
            return False
        self.onset[gauge] = t
        self.armed[gauge] = self.automated
        if gauge < 4:
            self.zone[gauge] = side if side in (-1, 1) else (1 if self.rng.uniform() < 0.5 else -1)
        else:
            self.light_on[gauge - 4] = not self.LIGHT_DEFAULT[gauge - 4]
        return True

    def _stop(self, gauge: int) -> None:
        self.onset[gauge], self.armed[gauge] = None, False
        if gauge < 4:
            self.zone[gauge] = 0
        else:
            self.light_on[gauge - 4] = self.LIGHT_DEFAULT[gauge - 4]

    def press(self, gauge: int, t: float) -> bool | None:
        """The operator presses ``gauge``'s key at ``t``: a hit (True), a false alarm (False), or
        nothing (None) while the task is automated (its keys do not respond)."""
        if self.automated:
            return None
        if self.onset[gauge] is None:
            self.false_alarms += 1
            return False
        self.hits += 1
        self.response_times.append(t - self.onset[gauge])
        self.resolved.append((self.onset[gauge], "hit", t - self.onset[gauge]))
        self._stop(gauge)
        return True

    def update(self, t: float) -> None:
        """One 200 ms update ending at ``t``: failure timers, then pointer moves."""
        for g in range(6):
            onset = self.onset[g]
            if onset is None:
                continue
            if self.armed[g] and t - onset >= self.AUTO_DELAY_S - _EPS:
                if self.automated:
                    self.auto_fixes += 1
                    self.auto_response_times.append(t - onset)
                    self.resolved.append((onset, "auto", t - onset))
                else:  # the solver's timer ran out after automation was switched off
                    self.misses += 1
                    self.resolved.append((onset, "miss", t - onset))
                self._stop(g)
            elif not self.armed[g] and t - onset >= self.TIMEOUT_S - _EPS:
                self.misses += 1
                self.resolved.append((onset, "miss", t - onset))
                self._stop(g)
        u = self.rng.uniform
        for s in range(4):
            lo, hi = self.ZONES[self.zone[s]]
            p = self.pos[s]
            if p < lo or p > hi:  # the zone changed: jump into it
                self.pos[s] = lo + min(int(u() * (hi - lo + 1)), hi - lo)
            else:
                step = 1 if u() < 0.5 else -1
                self.pos[s] = p + step if lo <= p + step <= hi else p - step

    @property
    def failing(self) -> list[int]:
        return [g for g, o in enumerate(self.onset) if o is not None]

    @property
    def gauges_out(self) -> int:
        """Scales whose pointer is outside the normal zone 3-7."""
        return sum(1 for p in self.pos if p < 3 or p > 7)

    @property
    def lights_out(self) -> int:
        """Lights not in their default state."""
        return sum(1 for i in range(2) if self.light_on[i] != self.LIGHT_DEFAULT[i])

    def oldest_failure_age(self, t: float) -> float:
        return max((t - o for o in self.onset if o is not None), default=0.0)


def _sine_table(incr: float) -> list[float]:
    """``sin`` of OpenMATB's phase sequence ``x = x + incr if x < 2*pi else 0`` over a period."""
    out, x = [], 0.0
    while True:
        x = x + incr if x < 2 * math.pi else 0.0
        out.append(math.sin(x))
        if x == 0.0:
            return out


class Tracking:
    """Compensatory tracking (OpenMATB ``track``), updated every 20 ms.

    The cursor is a sine-wave disturbance, ``0.005`` rad/update in x and ``0.006`` in y (periods
    of 1258 and 1049 updates, about 25.2 s and 21.0 s), of amplitude 0.8 of the reticle
    half-size, plus the integral of the joystick (rate control: a full deflection moves the
    cursor ``joystick_force`` px per update). Automation instead moves the cursor 1 px/update
    toward the centre on each axis (OpenMATB ``track`` with ``automaticsolver``; there the
    joystick's input is added on top of the automatic compensation, here the operator does not
    move the joystick while tracking is automated, so the two agree). The cursor is kept inside the reticle the way OpenMATB does.
    The target circle has radius ``target_proportion * half_size_px``. Errors are in px: the
    distance of the cursor from the reticle centre.
    """

    UPDATE_S = 0.02
    X_INCR = 0.005
    Y_INCR = 0.006
    GAIN_RATIO = 0.8
    _SIN_X = _sine_table(X_INCR)
    _SIN_Y = _sine_table(Y_INCR)

    def __init__(self, half_size_px: float = 100.0, target_proportion: float = 0.25, joystick_force: float = 1.0):
        self.half_size_px = float(half_size_px)
        self.target_proportion = float(target_proportion)
        self.joystick_force = float(joystick_force)
        self.automated = False
        self._kx = self._ky = -1  # phase indices into the sine tables
        self.moff_x = self.moff_y = self.x = self.y = 0.0  # joystick offset, cursor (px)

    @property
    def target_radius_px(self) -> float:
        return self.target_proportion * self.half_size_px

    @property
    def error_px(self) -> float:
        return math.hypot(self.x, self.y)

    @property
    def max_error_px(self) -> float:
        """Largest possible error: the reticle's corner."""
        return self.half_size_px * math.sqrt(2.0)

    def advance(self, n: int, jx: float = 0.0, jy: float = 0.0) -> tuple[float, int]:
        """Runs ``n`` 20 ms updates with the joystick held at ``(jx, jy)`` in [-1, 1]^2
        (ignored while automated).

        Returns:
            (sum of squared errors in px^2, number of updates with the cursor in the target).
        """
        sx, sy, nx, ny = self._SIN_X, self._SIN_Y, len(self._SIN_X), len(self._SIN_Y)
        gx = gy = self.half_size_px * self.GAIN_RATIO
        lim, r2 = self.half_size_px, self.target_radius_px ** 2
        auto, force = self.automated, self.joystick_force
        kx, ky, mx, my, x, y = self._kx, self._ky, self.moff_x, self.moff_y, self.x, self.y
        cx, cy = jx * force, jy * force
        sq, inside = 0.0, 0
        for _ in range(n):
            kx = kx + 1 if kx + 1 < nx else 0
            ky = ky + 1 if ky + 1 < ny else 0
            if auto:
                cx = 1.0 if -x >= 0 else -1.0
                cy = 1.0 if -y >= 0 else -1.0
            mx += cx
            my += cy
            x = sx[kx] * gx + mx
            y = sy[ky] * gy + my
            if x > lim or x < -lim:  # OpenMATB's reticle limit, neutralising the push outward
                d = x - (lim if x > 0 else -lim)
                x -= d
                if cx != 0 and d / cx > 0:
                    mx -= d + cx * force
            if y > lim or y < -lim:
                d = y - (lim if y > 0 else -lim)
                y -= d
                if cy != 0 and d / cy > 0:
                    my -= d + cy * force
            e2 = x * x + y * y
            sq += e2
            inside += e2 <= r2
        self._kx, self._ky, self.moff_x, self.moff_y, self.x, self.y = kx, ky, mx, my, x, y
        return sq, inside


#: Pumps 1-8 as (from tank, to tank, flow units/min); tanks indexed a=0 ... f=5.
PUMPS: tuple[tuple[int, int, float], ...] = (
    (2, 0, 800.0), (4, 0, 600.0), (3, 1, 800.0), (5, 1, 600.0),
    (4, 2, 600.0), (5, 3, 600.0), (0, 1, 400.0), (1, 0, 400.0),
)
TANKS = "abcdef"


class ResourceManagement:
    """Tanks A-F and pumps 1-8 (OpenMATB ``resman``), updated every 2 s.

    Tanks A and B start at 2500 (max 4000, target 2500) and leak ``leak_per_min``; C and D start
    at 1000 (max 2000); E and F are unlimited. An "on" pump moves its flow per minute (limited by
    what its source holds and what its destination can take); pumps into a full tank or out of an
    empty one switch off. Failed pumps move nothing and return to "off" when the failure ends.
    The study's acceptable range for A and B is 2000-3000. Levels are floats (OpenMATB truncates
    to integers per update). Pump states: 0 off, 1 on, -1 failed.

    Automation is OpenMATB's ``resman`` heuristic solver, applied to working pumps at each
    update: pumps drawing from the unlimited tanks E and F are always on; a pump into a target
    tank is switched on at or below 2450 and off at or above 2550; the A<->B pumps run only while
    their source tank is at or above the destination's target and the destination is at or below
    it. While automated the pump keys do not respond (``toggle`` is ignored). Remaining
    differences: OpenMATB truncates flows to whole units and waits ``wait_before_leak`` updates
    before the first leak.
    """

    UPDATE_S = 2.0
    TARGET = 2500.0
    RANGE = (2000.0, 3000.0)
    CAPACITY = (4000.0, 4000.0, 2000.0, 2000.0, math.inf, math.inf)
    START = (2500.0, 2500.0, 1000.0, 1000.0, 3000.0, 3000.0)
    DEPLETABLE = (True, True, True, True, False, False)
    FEEDERS = ((0, 1), (2, 3))  # pumps into A, into B
    SUPPLY = ((4, 2), (5, 3))  # (pump, tank): E->C, F->D

    def __init__(self, leak_per_min: float = 800.0):
        self.level, self.pump, self._fail_until = list(self.START), [0] * 8, [0.0] * 8
        self.leak_per_min, self.automated = float(leak_per_min), False

    def toggle(self, p: int) -> None:
        """The operator's key press on pump ``p`` (0-7); a failed pump does not respond, nor does
        any pump while the task is automated."""
        if self.automated:
            return
        self.pump[p] = 1 - self.pump[p] if self.pump[p] >= 0 else -1

    def fail_pump(self, p: int, t: float, duration_s: float) -> None:
        self.pump[p], self._fail_until[p] = -1, t + duration_s

    def out_of_range(self, tank: int) -> float:
        """Units by which target tank ``tank`` (0 = A, 1 = B) is outside 2000-3000."""
        lv, (lo, hi) = self.level[tank], self.RANGE
        return lo - lv if lv < lo else (lv - hi if lv > hi else 0.0)

    def desired_pumps(self, band: float) -> dict[int, int]:
        """Pump states a controller with hysteresis ``band`` (units around 2500) wants."""
        want = {6: 0, 7: 0}
        for tank, feeders in enumerate(self.FEEDERS):
            lv = self.level[tank]
            for p in feeders:
                if lv < self.TARGET - band:
                    want[p] = 1
                elif lv > self.TARGET + band * 0.5:
                    want[p] = 0
        for p, tank in self.SUPPLY:  # keep C and D stocked
            if self.level[tank] < 1200.0 or self.level[tank] > 1900.0:
                want[p] = int(self.level[tank] < 1200.0)
        return want

    AUTO_TOLERANCE = 50.0  # OpenMATB's solver: on at target - 50, off at target + 50

    def _automate(self) -> None:
        """OpenMATB's three heuristics, in its order, on every working pump."""
        lv, target = self.level, self.TARGET
        for p, (src, dst, _) in enumerate(PUMPS):
            if self.pump[p] < 0:
                continue
            if not self.DEPLETABLE[src] and self.pump[p] == 0:
                self.pump[p] = 1
            if dst < 2:  # a target tank
                if lv[dst] <= target - self.AUTO_TOLERANCE:
                    self.pump[p] = 1
                elif lv[dst] >= target + self.AUTO_TOLERANCE:
                    self.pump[p] = 0
            if src < 2 and dst < 2:  # A <-> B: equilibrate
                self.pump[p] = int(lv[src] >= target >= lv[dst])

    def update(self, t: float) -> None:
        """One 2 s update ending at ``t``: failures end, automation, leak, flows, cut-offs."""
        for p in range(8):  # failures end: the pump is off
            if self.pump[p] < 0 and t >= self._fail_until[p] - _EPS:
                self.pump[p] = 0
        if self.automated:
            self._automate()
        dt_min, lv = self.UPDATE_S / 60.0, self.level
        for tank in (0, 1):  # leak
            lv[tank] -= min(self.leak_per_min * dt_min, lv[tank])
        for p, (src, dst, flow) in enumerate(PUMPS):
            if self.pump[p] == 1:
                vol = min(flow * dt_min, lv[src], self.CAPACITY[dst] - lv[dst])
                if self.DEPLETABLE[src]:
                    lv[src] -= vol
                lv[dst] += vol
        for p, (src, dst, _) in enumerate(PUMPS):
            if self.pump[p] == 1 and (lv[dst] >= self.CAPACITY[dst] or lv[src] <= 0.0):
                self.pump[p] = 0

    @property
    def tanks_out(self) -> int:
        return int(self.out_of_range(0) > 0) + int(self.out_of_range(1) > 0)


class Communications:
    """Radios NAV1, NAV2, COM1, COM2 (OpenMATB ``communications``), at 1 s resolution.

    Frequencies are held in tenths of MHz over 108.0-137.0. A prompt names a callsign (own or
    other), a radio and a target frequency 5-6 MHz from that radio's current one. The audio lasts
    ``AUDIO_S`` (8 s: the paper's r1 grace period); an own-callsign prompt must be answered
    (radio selected, frequency tuned, confirmed) within 20 s of its onset or it times out.
    Confirming with no own prompt pending is a false response; confirming a wrong setting is an
    error.

    Automation is OpenMATB's ``communications`` solver at its 80 ms update: once the prompt's
    audio has ended, each update moves the selection one radio toward the prompt's radio, or,
    on that radio, tunes 0.1 MHz toward the target, or, when it is there, confirms. So a
    5-6 MHz change takes 4-5 s after the audio (a 12-13 s response from onset). While automated
    the operator's radio keys do not respond (``select``, ``tune`` and ``confirm`` are ignored).
    Remaining difference: the solver acts at 1 s resolution here, 12.5 of its updates at once,
    so its confirmation falls on the second after the one OpenMATB's would.
    """

    RADIOS = ("NAV1", "NAV2", "COM1", "COM2")
    F_MIN, F_MAX = 1080, 1370  # tenths of MHz
    DEADLINE_S = 20.0
    AUDIO_S = 8.0
    AUTO_UPDATE_S = 0.08  # OpenMATB's communications update: one solver action each

    def __init__(self, rng: RandomStream):
        self.freq = [self.F_MIN + rng.integer(self.F_MAX - self.F_MIN + 1) for _ in range(4)]
        self.selected = 0
        self.automated = False
        self.prompt: tuple[float, int, int] | None = None  # own prompt: (onset, radio, target)
        self.audio_until = -1.0
        self._auto_credit = 0.0  # solver updates owed since the last second
        self.reset_counters()

    def reset_counters(self) -> None:
        """Zeroes ``hits``, ``auto_hits``, ``errors`` (wrong setting confirmed),
        ``false_responses``, ``timeouts``, the operator's response times and automation's (s from onset),
        and ``resolved``: ``(onset, outcome, s from onset)`` of each own prompt ended, outcome
        ``"hit"``, ``"auto"``, ``"error"`` or ``"timeout"``."""
        self.hits = self.auto_hits = self.errors = self.false_responses = self.timeouts = 0
        self.response_times: list[float] = []
        self.auto_response_times: list[float] = []
        self.resolved: list[tuple[float, str, float]] = []

    def start_prompt(self, t: float, own: bool, radio: int, offset_tenths: int) -> None:
        """A prompt at ``t``; a new own prompt replaces (times out) a pending one."""
        self.audio_until = t + self.AUDIO_S
        if not own:
            return
        if self.prompt is not None:
            self.timeouts += 1
            self.resolved.append((self.prompt[0], "timeout", t - self.prompt[0]))
        cur = self.freq[radio]
        target = cur + offset_tenths if cur + offset_tenths <= self.F_MAX else cur - offset_tenths
        self.prompt = (t, radio, target)

    def audio_playing(self, t: float) -> bool:
        return t < self.audio_until

    @property
    def radio_ok(self) -> float:
        """1 if the selected radio is the pending prompt's (1 when none is pending)."""
        return 1.0 if self.prompt is None or self.selected == self.prompt[1] else 0.0

    @property
    def freq_ok(self) -> float:
        """1 if the prompt's radio is on the target frequency (1 when none is pending)."""
        return 1.0 if self.prompt is None or self.freq[self.prompt[1]] == self.prompt[2] else 0.0

    def elapsed(self, t: float) -> float:
        return t - self.prompt[0] if self.prompt is not None else 0.0

    def select(self, radio: int) -> None:
        if not self.automated:
            self.selected = radio

    def tune(self, delta_tenths: int) -> None:
        if self.automated:
            return
        f = self.freq[self.selected] + delta_tenths
        self.freq[self.selected] = min(max(f, self.F_MIN), self.F_MAX)

    def confirm(self, t: float, by_automation: bool = False) -> str:
        """Validates the current setting: ``"hit"``, ``"error"`` or ``"false_response"`` (None: the
        operator's keys do not respond while the task is automated)."""
        if self.automated and not by_automation:
            return None
        if self.prompt is None:
            self.false_responses += 1
            return "false_response"
        onset, radio, target = self.prompt
        self.prompt = None
        if self.selected != radio or self.freq[radio] != target:
            self.errors += 1
            self.resolved.append((onset, "error", t - onset))
            return "error"
        if by_automation:
            self.auto_hits += 1
            self.auto_response_times.append(t - onset)
        else:
            self.hits += 1
            self.response_times.append(t - onset)
        self.resolved.append((onset, "auto" if by_automation else "hit", t - onset))
        return "hit"

    def update(self, t: float) -> None:
        """End of a second at ``t``: automation (the solver's updates in the second), then the
        20 s deadline."""
        if self.prompt is None:
            self._auto_credit = 0.0
            return
        onset, radio, target = self.prompt
        if self.automated and t - 1.0 >= onset + self.AUDIO_S - _EPS:
            self._auto_credit += 1.0 / self.AUTO_UPDATE_S
            while self._auto_credit >= 1.0 - _EPS and self.prompt is not None:
                self._auto_credit -= 1.0
                if self.selected != radio:
                    self.selected += 1 if radio > self.selected else -1
                elif self.freq[radio] != target:
                    self.freq[radio] += 1 if target > self.freq[radio] else -1
                else:
                    self.confirm(t, by_automation=True)
                    self._auto_credit = 0.0
            if self.prompt is None:
                return
        else:
            self._auto_credit = 0.0
        if t - onset >= self.DEADLINE_S - _EPS:
            self.timeouts, self.prompt = self.timeouts + 1, None
            self.resolved.append((onset, "timeout", t - onset))
