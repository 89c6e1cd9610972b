"""Physiology at 1 Hz from the operator's arousal, its 30 s window summaries, and the workload estimate.

The input is ``Operator.arousal``: the latent workload W (its demand-driven part plus the hidden
arousal/fatigue drift) less boredom's de-arousal (issue 33); "W" below means that input.

Signals (shared/FACTS.md "Physiology under workload"), each ``base + gain * W`` plus an AR(1)
physiological fluctuation and white sensor noise, with per-participant bases and gains
(``Participant``):

========== ======================================= ===== ============ =============
signal     meaning                                 unit  AR(1) phi/sd sensor noise sd
========== ======================================= ===== ============ =============
hr         heart rate (BioHarness)                 bpm   0.95 / 2.5   1.0
hrv        heart-rate variability, RMSSD           ms    0.90 / 5.0   4.0
resp       respiration rate                        1/min 0.90 / 1.0   0.8
posture    forward trunk inclination               deg   0.98 / 2.0   0.5
pitch      speech fundamental frequency            Hz    0.80 / 5.0   6.0
intensity  speech intensity                        dB    0.80 / 1.5   1.5
noise      ambient noise (+8 dB audio; loud room)  dB(A) -            1.5
========== ======================================= ===== ============ =============

Samples are clipped to sensor ranges (``SENSOR_RANGES``). Window features are computed over the last 30 samples (30 s) every 5 s (one env step): the
mean, the sample SD and the least-squares slope (unit/s). The window is primed at reset with a
30 s resting baseline (``W`` at its initial value), which also calibrates the estimator.

**Baseline correction** (issue 33): as a real pipeline does, the window means are reported
relative to the participant's own resting baseline (the primed window's means, ``rest``), so a
mean feature is the change from rest (``hr_mean`` = bpm above the participant's resting heart
rate); SDs and slopes need no correction. ``features(corrected=False)`` gives the raw values.

The workload estimate has five channels and their sum (``overall``), VACP-style: each channel is
a task-state demand (the tasks that are not automated, their event load, audio and speech
activity, manual input) plus, for ``cognitive``, a physiology index (HRV drop, HR and respiration
rise against the participant's baseline), plus Gaussian noise. It is calibrated so ``overall`` is
about 18-19 in underload, 27-34 in normal load and 33-39 in overload (Singh & Heard 2022).
"""

from __future__ import annotations

import numpy as np

from rlformulate.envs.matb.operator import Participant
from rlformulate.envs.matb.randomness import RandomStream

__all__ = [
    "PHYSIO_FEATURES", "SENSOR_RANGES", "SIGNALS", "WL_CHANNEL_MAX", "WL_FEATURES",
    "PhysiologySimulator", "WorkloadEstimator",
]

SIGNALS: tuple[str, ...] = ("hr", "hrv", "resp", "posture", "pitch", "intensity", "noise")
STATS: tuple[str, ...] = ("mean", "sd", "slope")
#: ``{signal}_{stat}``, signal-major.
PHYSIO_FEATURES: tuple[str, ...] = tuple(f"{s}_{k}" for s in SIGNALS for k in STATS)
WL_CHANNELS: tuple[str, ...] = ("cognitive", "physical", "speech", "visual", "auditory")
WL_FEATURES: tuple[str, ...] = tuple(f"wl_{c}" for c in WL_CHANNELS) + ("wl_overall",)

#: Sensor ranges every sample is clipped to (the slope and SD bounds follow from them).
SENSOR_RANGES: dict[str, tuple[float, float]] = {
    "hr": (30.0, 220.0), "hrv": (5.0, 250.0), "resp": (4.0, 60.0), "posture": (-90.0, 90.0),
    "pitch": (50.0, 500.0), "intensity": (20.0, 120.0), "noise": (20.0, 120.0),
}
_LO = np.array([lo for lo, _ in SENSOR_RANGES.values()])
_HI = np.array([hi for _, hi in SENSOR_RANGES.values()])
WL_CHANNEL_MAX = 50.0  # each estimated channel is on a 0-50 scale; overall = their sum

WINDOW_S = 30
_PHI = np.array([0.95, 0.90, 0.90, 0.98, 0.80, 0.80, 0.0])
_AR_SD = np.array([2.5, 5.0, 1.0, 2.0, 5.0, 1.5, 0.0])
_SENSOR_SD = np.array([1.0, 4.0, 0.8, 0.5, 6.0, 1.5, 1.5])
#: Per unit of the operator's hidden drowsiness (ninth calibration): heart rate falls and RMSSD rises
#: (vagal dominance grows with mental fatigue and time on task: Matuz et al. 2021, Frontiers in
#: Physiology 12:610811), the trunk slumps forward and the voice gets quieter (sleepiness in speech:
#: Krajewski et al. 2009, Behavior Research Methods 41:795); respiration and pitch are unmoved. Unlike
#: workload (HR, respiration up, HRV down together) this pattern separates the two.
FATIGUE_GAIN = np.array([-4.0, 20.0, 0.0, 8.0, 0.0, -2.0, 0.0])
#: Speech intensity rises by this many dB per dB of ambient noise above the room's own level (the Lombard
#: effect; Lane & Tranel 1971, J Speech Hear Res 14:677); the noise channel hears the noise itself.
LOMBARD_DB_PER_DB = 0.4
_INNOV_SD = _AR_SD * np.sqrt(1.0 - _PHI ** 2)
_T = np.arange(WINDOW_S, dtype=np.float64) - (WINDOW_S - 1) / 2.0
_T_SS = float((_T ** 2).sum())


class PhysiologySimulator:
    """Generates the seven signals at 1 Hz and keeps the last 30 s of them."""

    def __init__(self, person: Participant, rng: np.random.Generator):
        p = person
        self.base = np.array([p.hr_base, p.hrv_base, p.resp_base, p.posture_base, p.pitch_base,
                              p.intensity_base, p.noise_base])
        self.gain = np.array([p.hr_gain, p.hrv_gain, p.resp_gain, p.posture_gain, p.pitch_gain,
                              p.intensity_gain, 0.0])
        self.rng = rng
        self.ar = rng.standard_normal(len(SIGNALS)) * _AR_SD
        self.window = np.zeros((WINDOW_S, len(SIGNALS)))
        self.rest: np.ndarray | None = None  # the resting baseline's means (``prime``)

    def generate(self, w: np.ndarray, audio: np.ndarray, fatigue: np.ndarray | None = None,
                 ambient: np.ndarray | None = None) -> np.ndarray:
        """Samples for seconds with latent workloads ``w`` (n,), audio flags (n,), the hidden
        drowsiness (n,; ``FATIGUE_GAIN`` per unit, none if None) and the ambient noise above the
        room's own level (n,, dB; none if None): (n, 7)."""
        f = np.zeros(len(w)) if fatigue is None else fatigue
        n = len(w)
        innov = self.rng.standard_normal((n, len(SIGNALS))) * _INNOV_SD
        sensor = self.rng.standard_normal((n, len(SIGNALS))) * _SENSOR_SD
        out = np.empty((n, len(SIGNALS)))
        ar = self.ar
        for i in range(n):
            ar = _PHI * ar + innov[i]
            out[i] = self.base + self.gain * w[i] + FATIGUE_GAIN * f[i] + ar + sensor[i]
        self.ar = ar
        out[:, 6] += 8.0 * audio
        if ambient is not None:
            out[:, 6] += ambient
            out[:, 5] += LOMBARD_DB_PER_DB * ambient
        return np.clip(out, _LO, _HI, out=out)

    def push(self, samples: np.ndarray) -> None:
        """Appends 1 Hz samples (n, 7) to the 30 s window."""
        n = len(samples)
        if n >= WINDOW_S:
            self.window[:] = samples[-WINDOW_S:]
        else:
            self.window[:-n] = self.window[n:]
            self.window[-n:] = samples

    def prime(self, w0: float) -> None:
        """Fills the window with a 30 s resting baseline at workload ``w0``; its means become ``rest``."""
        self.push(self.generate(np.full(WINDOW_S, w0), np.zeros(WINDOW_S)))
        self.rest = self.window.mean(axis=0)

    def features(self, corrected: bool = True) -> np.ndarray:
        """(21,) mean, sd, slope of each signal over the window, in ``PHYSIO_FEATURES`` order; the
        means relative to ``rest`` unless ``corrected`` is False (or before ``prime``)."""
        x = self.window
        mean = x.mean(axis=0)
        if corrected and self.rest is not None:
            mean = mean - self.rest
        sd = x.std(axis=0, ddof=1)
        slope = (_T @ (x - x.mean(axis=0))) / _T_SS
        return np.stack([mean, sd, slope], axis=1).ravel()


class WorkloadEstimator:
    """The noisy multimodal workload estimate (five channels and ``overall``)."""

    def __init__(self, rng: RandomStream):
        self.rng = rng
        self.baseline: np.ndarray | None = None  # window means at rest

    def calibrate(self, physio_features: np.ndarray) -> None:
        self.baseline = physio_features[0::3].copy()

    def estimate(
        self,
        physio_features: np.ndarray,
        demand: tuple[float, float, float, float],
        auto: int,
        audio_frac: float,
        speaking_frac: float,
        manual_frac: float,
    ) -> np.ndarray:
        """(6,) estimate in ``WL_FEATURES`` order.

        Args:
            physio_features: Current window features (21,).
            demand: Mean task demands over the step (``operator.task_demand`` order).
            auto: Index of the automated task, -1 for none.
            audio_frac / speaking_frac / manual_frac: Shares of the step with prompt audio,
                with the operator answering a prompt, and with manual input.
        """
        m = [0.3 if k == auto else 1.0 for k in range(4)]
        d_sys, d_trk, d_res, d_com = (d * mk for d, mk in zip(demand, m))
        mean = physio_features[0::3]
        base = self.baseline if self.baseline is not None else mean
        z = (-(mean[1] - base[1]) / 10.0 + (mean[0] - base[0]) / 5.0 + (mean[2] - base[2]) / 2.0) / 3.0
        n = self.rng.normal
        cognitive = 1.9 + 9.1 * (d_sys + d_res + d_com) + 5.2 * d_trk + 2.6 * z + n(0.0, 1.0)
        visual = 1.2 + 10.4 * (d_sys + d_trk) + 6.5 * d_res + n(0.0, 1.0)
        physical = 0.6 + 5.2 * manual_frac + 7.8 * d_trk * m[1] + n(0.0, 0.65)
        auditory = 6.5 * audio_frac + 0.13 * (mean[6] - base[6]) + n(0.0, 0.5)
        speech = 5.2 * speaking_frac + 0.065 * (mean[4] - base[4]) + n(0.0, 0.5)
        ch = np.clip([cognitive, physical, speech, visual, auditory], 0.0, WL_CHANNEL_MAX)
        return np.append(ch, ch.sum())
