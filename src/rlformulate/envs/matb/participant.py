"""One simulated MATB-II participant's traits (``Participant``) and the tasks' momentary demand
(``task_demand``), the inputs of the simulated operator (``operator.Operator``), which re-exports
both. Split from ``operator`` (issue 33) to keep each module to one responsibility.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rlformulate.envs.matb.tasks import (
    Communications,
    ResourceManagement,
    SystemMonitoring,
    Tracking,
)

__all__ = ["TASKS", "Participant", "task_demand"]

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
    drift_scale: float = 1.0  # x drift_sd: the amplitude of the hidden arousal/fatigue drift
    boredom: float = 1.0  # x bored_per_min: how fast automation in underload erodes attention
    fatigue_scale: float = 1.0  # x fatigue_sd: the amplitude of the hidden drowsiness (ninth calibration)

    @classmethod
    def draw(cls, pid: int) -> Participant:
        r = np.random.default_rng([int(pid), 0x4D415442])
        n = r.normal
        return cls(
            pid=int(pid),
            skill=float(np.clip(n(1.0, 0.15), 0.6, 1.4)),
            wl_sensitivity=float(np.clip(math.exp(n(0.0, 0.2)), 0.6, 1.6)),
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
            drift_scale=float(np.clip(math.exp(n(0.0, 0.4)), 0.4, 2.5)),
            boredom=float(np.clip(math.exp(n(0.0, 0.4)), 0.4, 2.5)),
            fatigue_scale=float(np.clip(math.exp(n(0.0, 0.4)), 0.4, 2.5)),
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
