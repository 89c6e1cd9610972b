"""``rlformulate/MATB-v0``: MATB-II with an automation agent and a simulated operator.

Time: the simulation's timestep is 1 s of simulated time (the study's), with sub-steps for the
faster tasks (system monitoring every 200 ms, tracking every 20 ms; resource management updates
every 2 s). One automation decision holds for 5 s, so **one env step = 5 simulated seconds**;
the default 52.5-min session is 630 steps. The episode ends with ``truncated=True`` at the end of
the schedule (``terminated`` is always False).

Actions (``Discrete(5)``): 0 = no automation, 1 = automate system monitoring, 2 = tracking,
3 = resource management, 4 = communications. Exactly one task (or none) is automated; the others
return to the operator.

Observation: a flat float32 Box of named features (``FEATURES``), in three groups
(``FEATURE_GROUPS``): ``task`` (task state over the last step, the operator's engagement, the
current automation), ``physio`` (30 s window mean/sd/slope of seven signals, 5 s stride; the
means relative to the participant's resting baseline) and
``wl`` (the workload estimate). Counts and shares in ``task`` are over the last step.

Reward: ``r3 = p * r1 + q * r2`` with the components and weights of ``rewards.py``;
``info["reward_components"]`` holds every component so any candidate can be relabelled.
``info`` also carries ground truth: ``latent_workload``, ``condition``, ``performance`` (the
step's task counters; ``metrics.SessionMetrics`` turns a session of them into the paper's table:
it reads the response times of the operator and of automation, ``resman_tank_s_out`` =
tank-seconds A/B spent outside 2000-3000 in the step, and ``sysmon_resolved`` / ``comm_resolved``:
each failure or own prompt ended in the step, as ``(onset s, outcome, s from onset)``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from rlformulate.envs.matb.operator import TASKS, Operator, Participant, task_demand
from rlformulate.envs.matb.operator_params import CALIBRATED, OperatorParams
from rlformulate.envs.matb.physiology import (
    PHYSIO_FEATURES,
    SENSOR_RANGES,
    WL_CHANNEL_MAX,
    WL_FEATURES,
    PhysiologySimulator,
    WorkloadEstimator,
)
from rlformulate.envs.matb.randomness import RandomStream
from rlformulate.envs.matb.rewards import (
    R1_WEIGHTS,
    R2_WEIGHTS,
    R3_PQ,
    REWARD_COMPONENTS,
    comm_timeout_term,
    weighted_sum,
)
from rlformulate.envs.matb.schedule import DEFAULT_BLOCK_S, parse_schedule, plan_session
from rlformulate.envs.matb.tasks import (
    Communications,
    ResourceManagement,
    SystemMonitoring,
    Tracking,
)

__all__ = ["ACTION_MEANINGS", "DECISION_S", "FEATURES", "FEATURE_GROUPS", "TASK_FEATURES", "MATBEnv"]

DECISION_S = 5  # simulated seconds per env step
_SUBSTEPS = 5  # 200 ms system-monitoring updates per second
_TRACK_PER_SUBSTEP = 10  # 20 ms tracking updates per 200 ms

ACTION_MEANINGS: tuple[str, ...] = ("none",) + TASKS

TASK_FEATURES: tuple[str, ...] = (
    "sysmon_gauges_out",  # scales outside 3-7 now
    "sysmon_lights_out",  # lights off their default now
    "sysmon_oldest_failure_s",  # age of the oldest active failure, 0 if none
    "sysmon_hits",  # failures the operator fixed in the step
    "sysmon_misses",  # failures that timed out in the step
    "sysmon_false_alarms",
    "track_error_px",  # RMS cursor-centre distance over the step
    "track_in_target",  # share of tracking updates with the cursor in the target
    "track_cursor_x_px",
    "track_cursor_y_px",
    "track_target_radius_px",
    "tank_a", "tank_b", "tank_c", "tank_d",  # units
    "resman_tanks_out",  # target tanks outside 2000-3000 now
    "resman_pumps_on",
    "resman_pumps_failed",
    "comm_prompt_pending",  # an own-callsign prompt awaits an answer
    "comm_prompt_elapsed_s",  # its age, 0 if none
    "comm_audio_playing",  # share of the step with prompt audio
    "comm_radio_ok",
    "comm_freq_ok",
    "comm_timeouts",  # in the step
    "engaged_sysmon", "engaged_tracking", "engaged_resman", "engaged_comm",  # share of the step
    "human_idle",  # share of the step with no operator input
    "auto_sysmon", "auto_tracking", "auto_resman", "auto_comm",  # the current automation
)
FEATURES: tuple[str, ...] = TASK_FEATURES + PHYSIO_FEATURES + WL_FEATURES
FEATURE_GROUPS: dict[str, list[str]] = {
    "task": list(TASK_FEATURES),
    "physio": list(PHYSIO_FEATURES),
    "wl": list(WL_FEATURES),
}


def _feature_bounds(half_size_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of every feature, float32 (60,): task ranges, sensor ranges, estimate scale.

    Task features not listed are shares or flags in [0, 1]; event counts per step are capped at
    50 (far above what 5 s can hold).
    """
    r = half_size_px
    high = {
        "sysmon_gauges_out": 4, "sysmon_lights_out": 2, "sysmon_oldest_failure_s": SystemMonitoring.TIMEOUT_S,
        "sysmon_hits": 50, "sysmon_misses": 50, "sysmon_false_alarms": 50, "comm_timeouts": 50,
        "track_error_px": r * np.sqrt(2.0), "track_cursor_x_px": r, "track_cursor_y_px": r,
        "track_target_radius_px": r, "tank_a": 4000, "tank_b": 4000, "tank_c": 2000, "tank_d": 2000,
        "resman_tanks_out": 2, "resman_pumps_on": 8, "resman_pumps_failed": 8,
        "comm_prompt_elapsed_s": Communications.DEADLINE_S,
    }
    lo = [-r if n.startswith("track_cursor") else 0.0 for n in TASK_FEATURES]
    hi = [float(high.get(n, 1.0)) for n in TASK_FEATURES]
    for s_lo, s_hi in SENSOR_RANGES.values():  # mean (change from the resting baseline), sd, slope
        lo += [-(s_hi - s_lo), 0.0, -(s_hi - s_lo)]
        hi += [s_hi - s_lo, s_hi - s_lo, s_hi - s_lo]
    n_ch = len(WL_FEATURES) - 1
    lo += [0.0] * (n_ch + 1)
    hi += [WL_CHANNEL_MAX] * n_ch + [WL_CHANNEL_MAX * n_ch]
    return np.array(lo, dtype=np.float32), np.array(hi, dtype=np.float32)


class MATBEnv(gymnasium.Env):
    """MATB-II automation as an MDP over a simulated operator.

    Args:
        schedule: Session blocks (``schedule.parse_schedule``); None = OL-UL-OL-NL-UL-NL-OL.
        block_s: Duration of blocks given by condition name only (s, multiple of 5).
        participant: Simulated participant id; None draws one per episode from the seed.
        reward_pq: ``(p, q)`` of the env reward ``r3 = p * r1 + q * r2``.
        tracking_half_size_px: Reticle half-size; 100 px puts the simulated operator's tracking
            RMSE in the study's 18-32 px.
        operator_params: The simulated operator's constants (``OperatorParams``); default the
            calibrated record ``operator_params.CALIBRATED``. Variants are values:
            ``dataclasses.replace(CALIBRATED, vigil_per_min=0.0)``.

    ``reset(options=...)`` accepts ``participant``, ``schedule`` and ``block_s`` for one episode.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        schedule: list[Any] | None = None,
        block_s: float = DEFAULT_BLOCK_S,
        participant: int | None = None,
        reward_pq: tuple[float, float] = R3_PQ,
        tracking_half_size_px: float = 100.0,
        operator_params: OperatorParams = CALIBRATED,
    ):
        if not isinstance(operator_params, OperatorParams):
            raise TypeError(f"operator_params: an OperatorParams record, not {type(operator_params).__name__}")
        self.operator_params = operator_params
        self.schedule, self.block_s, self.participant = schedule, float(block_s), participant
        parse_schedule(schedule, self.block_s)  # fail early on a bad schedule
        self.reward_pq = (float(reward_pq[0]), float(reward_pq[1]))
        self.tracking_half_size_px = float(tracking_half_size_px)
        self.feature_names: tuple[str, ...] = FEATURES
        self.feature_groups: dict[str, list[str]] = {k: list(v) for k, v in FEATURE_GROUPS.items()}
        low, high = _feature_bounds(self.tracking_half_size_px)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Discrete(len(ACTION_MEANINGS))
        self.last_obs: np.ndarray | None = None
        self._t: float | None = None

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = set(opts) - {"participant", "schedule", "block_s"}
        if unknown:
            raise ValueError(f"reset options: unknown keys {sorted(unknown)}; use participant, schedule, block_s")
        rng = self.np_random
        pid = opts.get("participant", self.participant)
        pid = int(rng.integers(1_000_000)) if pid is None else int(pid)
        blocks = parse_schedule(opts.get("schedule", self.schedule), float(opts.get("block_s", self.block_s)))
        self.plan = plan_session(blocks, rng)
        self.person = Participant.draw(pid)
        self.rs = RandomStream(rng)
        first = blocks[0].condition
        self.sm = SystemMonitoring(self.rs)
        self.trk = Tracking(self.tracking_half_size_px, first.target_proportion)
        self.rm = ResourceManagement(first.leak_per_min)
        self.cm = Communications(self.rs)
        # the hidden drift's own stream: one draw here, so every agent meets the same drift
        self.op = Operator(self.person, self.rs, params=self.operator_params,
                           drift_rng=np.random.default_rng([pid, int(rng.integers(2**31))]))
        self.physio = PhysiologySimulator(self.person, rng)
        self.physio.prime(self.op.arousal)
        self.estimator = WorkloadEstimator(self.rs)
        self.estimator.calibrate(self.physio.features())
        self._t, self._auto, self._cursor, self._tank_s_out = 0.0, -1, [0, 0, 0], 0.0
        demand = task_demand(self.sm, self.trk, self.rm, self.cm, 0.0)
        stats = {"err2": self.trk.error_px ** 2, "in_target": float(self.trk.error_px <= self.trk.target_radius_px),
                 "audio": 0.0, "engaged": [0.0] * 4, "idle": 0.0, "speaking": 0.0, "demand": demand}
        self.last_obs = self._observe(stats)
        return self.last_obs.copy(), self._info({}, stats, blocks[0].condition.name)

    def step(self, action):
        if self._t is None:
            raise RuntimeError("step() before reset(): call env.reset(seed=...) first")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in Discrete(5): 0 none, 1 sysmon, 2 tracking, 3 resman, 4 comm")
        auto = int(action) - 1
        t0 = self._t
        condition = self.plan.block_at(t0).condition.name
        self.sm.set_automated(auto == 0, t0)
        self.trk.automated, self.rm.automated, self.cm.automated = auto == 1, auto == 2, auto == 3
        self._auto = auto
        self.sm.reset_counters()
        self.cm.reset_counters()
        comp = dict.fromkeys(REWARD_COMPONENTS, 0.0)
        w, arousal, audio, fatigue, ambient, engaged = [], [], [], [], [], [0.0] * 4
        err2 = in_target = idle = speaking = 0.0
        demand_sum = [0.0] * 4
        self._tank_s_out = 0.0
        for _ in range(DECISION_S):
            s = self._second(self._t, auto, comp)
            self._t += 1.0
            w.append(self.op.W)
            arousal.append(self.op.arousal)
            fatigue.append(self.op.fatigue)
            ambient.append(self.op.ambient_db)
            audio.append(s["audio"])
            err2 += s["err2"]
            in_target += s["in_target"]
            idle += s["idle"]
            speaking += s["speaking"]
            if self.op.focus >= 0:
                engaged[self.op.focus] += 1.0 / DECISION_S
            demand_sum = [a + b for a, b in zip(demand_sum, s["demand"])]
        comp["sysmon_fixes"] = float(self.sm.hits + self.sm.auto_fixes)
        self.physio.push(self.physio.generate(np.array(arousal), np.array(audio), np.array(fatigue),
                                              np.array(ambient)))  # physiology reads arousal
        stats = {"err2": err2 / DECISION_S, "in_target": in_target / DECISION_S, "audio": sum(audio) / DECISION_S,
                 "engaged": engaged, "idle": idle / DECISION_S, "speaking": speaking / DECISION_S,
                 "demand": tuple(d / DECISION_S for d in demand_sum)}
        self.last_obs = self._observe(stats)
        p, q = self.reward_pq
        reward = p * weighted_sum(comp, R1_WEIGHTS) + q * weighted_sum(comp, R2_WEIGHTS)
        truncated = self._t >= self.plan.duration_s - 1e-9
        info = self._info(comp, stats, condition)
        info["latent_workload_mean"] = float(np.mean(w))
        info["hidden_state"] = float(self.op.H)
        return self.last_obs.copy(), float(reward), False, truncated, info

    # ------------------------------------------------------------------ one simulated second
    def _second(self, t: float, auto: int, comp: dict[str, float]) -> dict[str, Any]:
        plan, sm, trk, rm, cm, op = self.plan, self.sm, self.trk, self.rm, self.cm, self.op
        cond = plan.block_at(t).condition
        trk.target_proportion, rm.leak_per_min = cond.target_proportion, cond.leak_per_min
        cur = self._cursor
        while cur[1] < len(plan.comm) and plan.comm[cur[1]][0] < t + 1.0 - 1e-9:
            cm.start_prompt(*plan.comm[cur[1]])
            cur[1] += 1
        while cur[2] < len(plan.pumps) and plan.pumps[cur[2]][0] < t + 1.0 - 1e-9:
            pt, pump, dur = plan.pumps[cur[2]]
            rm.fail_pump(pump, pt, dur)
            cur[2] += 1
        audio = float(cm.audio_playing(t + 0.5))
        op.begin_second(t, sm, trk, rm, cm, auto)
        err2, inside = 0.0, 0
        for k in range(1, _SUBSTEPS + 1):
            now = t + k / _SUBSTEPS
            while cur[0] < len(plan.sysmon) and plan.sysmon[cur[0]][0] <= now + 1e-9:
                onset, gauge = plan.sysmon[cur[0]]
                sm.start_failure(gauge, onset)
                cur[0] += 1
            g = op.due_press(now)
            if g is not None:
                sm.press(g, now)
            sm.update(now)
            jx, jy = op.joystick(trk, auto == 1)
            sq, ins = trk.advance(_TRACK_PER_SUBSTEP, jx, jy)
            err2 += sq
            inside += ins
        t1 = t + 1.0
        if abs(t1 / rm.UPDATE_S - round(t1 / rm.UPDATE_S)) < 1e-9:
            rm.update(t1)
        cm.update(t1)
        demand = task_demand(sm, trk, rm, cm, t1)
        idle = op.end_second(demand, auto)
        n_trk = _SUBSTEPS * _TRACK_PER_SUBSTEP
        err = (err2 / n_trk) ** 0.5
        ok = (cm.radio_ok + cm.freq_ok) / 2.0
        oor = rm.out_of_range(0) + rm.out_of_range(1)
        self._tank_s_out += rm.tanks_out
        comp["sysmon_gauges_out"] -= sm.gauges_out
        comp["sysmon_lights_out"] -= sm.lights_out
        comp["track_error"] -= err
        comp["resman_out_of_range"] -= oor
        comp["comm_timeout"] += comm_timeout_term(cm.elapsed(t1) if cm.prompt is not None else None,
                                                  cm.radio_ok, cm.freq_ok)
        comp["human_idle"] -= float(idle)
        comp["automation_on"] -= float(auto >= 0)
        comp["track_bonus"] += max(trk.max_error_px / 2.0 - err, 0.0)
        comp["resman_in_range"] += float(rm.out_of_range(0) == 0) + float(rm.out_of_range(1) == 0)
        comp["comm_ok"] += ok
        comp["human_active"] += float(not idle)
        comp["no_automation"] += float(auto < 0)
        return {"err2": err2 / n_trk, "in_target": inside / n_trk, "audio": audio, "idle": float(idle),
                "speaking": float(op.focus == 3 and op.acted), "demand": demand}

    # ------------------------------------------------------------------ observation & info
    def _observe(self, st: dict[str, Any]) -> np.ndarray:
        sm, trk, rm, cm, t, auto = self.sm, self.trk, self.rm, self.cm, self._t, self._auto
        task = [
            sm.gauges_out, sm.lights_out, sm.oldest_failure_age(t), sm.hits, sm.misses, sm.false_alarms,
            st["err2"] ** 0.5, st["in_target"], trk.x, trk.y, trk.target_radius_px,
            rm.level[0], rm.level[1], rm.level[2], rm.level[3], rm.tanks_out,
            sum(1 for s in rm.pump if s == 1), sum(1 for s in rm.pump if s < 0),
            float(cm.prompt is not None), cm.elapsed(t), st["audio"], cm.radio_ok, cm.freq_ok, cm.timeouts,
            *st["engaged"], st["idle"],
            *(float(auto == k) for k in range(4)),
        ]
        physio = self.physio.features()
        wl = self.estimator.estimate(physio, st["demand"], auto, st["audio"], st["speaking"], 1.0 - st["idle"])
        return np.concatenate([np.asarray(task, dtype=np.float64), physio, wl]).astype(np.float32)

    def _info(self, comp: dict[str, float], st: dict[str, Any], condition: str) -> dict[str, Any]:
        sm, cm, op = self.sm, self.cm, self.op
        return {
            "reward_components": dict(comp) if comp else dict.fromkeys(REWARD_COMPONENTS, 0.0),
            "t_s": float(self._t),
            "condition": condition,
            "participant": self.person.pid,
            "latent_workload": float(op.W),
            "fatigue": float(op.fatigue),
            "ambient_noise_db": float(op.ambient_db),
            "engaged_task": TASKS[op.focus] if op.focus >= 0 else "none",
            "performance": {
                "track_rmse_px": float(st["err2"] ** 0.5),
                "sysmon_hits": sm.hits, "sysmon_misses": sm.misses, "sysmon_false_alarms": sm.false_alarms,
                "sysmon_auto_fixes": sm.auto_fixes, "sysmon_response_times": list(sm.response_times),
                "sysmon_auto_response_times": list(sm.auto_response_times),
                "sysmon_resolved": list(sm.resolved),
                "resman_tanks_out": self.rm.tanks_out, "resman_tank_s_out": float(self._tank_s_out),
                "comm_hits": cm.hits, "comm_auto_hits": cm.auto_hits, "comm_timeouts": cm.timeouts,
                "comm_errors": cm.errors, "comm_false_responses": cm.false_responses,
                "comm_response_times": list(cm.response_times),
                "comm_auto_response_times": list(cm.auto_response_times),
                "comm_resolved": list(cm.resolved),
            },
        }
