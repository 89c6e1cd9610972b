"""The simulated operator's calibration constants, as one frozen record.

``OperatorParams`` holds every constant ``operator.Operator`` reads; its defaults are the current
calibration, ``CALIBRATED``, fitted in eight calibrations against the paper's RB row (issue 19, issue 33;
docs/matb-calibration.md gives each changed constant's values and why). A variant is a value,
not a patch::

    import dataclasses
    no_decrement = dataclasses.replace(CALIBRATED, vigil_per_min=0.0, vigil_rt_per_min=0.0)
    env = MATBEnv(operator_params=no_decrement)

W is the operator's latent workload (its demand-driven part plus the hidden drift); "x response-time scale" means the value is stretched by
``Operator._rt_scale`` (load and skill).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["CALIBRATED", "OperatorParams", "with_settings"]


@dataclass(frozen=True, kw_only=True)
class OperatorParams:
    """Calibration constants of the simulated MATB-II operator (``operator.Operator``)."""

    tau_s: float = 15.0  # time constant (s) of the latent workload's first-order update
    automated_residual: float = 0.2  # share of an automated task's demand left (monitoring it)
    switch_s: float = 0.4  # time (s) a switch of focus costs
    tune_tenths_per_s: int = 20  # held arrow key: 2 MHz/s
    deadband_px: float = 5.0  # no joystick input while the cursor is this close to the centre
    rt_load: float = 2.25  # response times stretch by 1 + rt_load * max(W - 0.3, 0) (and divide by skill)
    # perception (per simulated second)
    notice_focus: float = 0.8  # a failure on the panel in focus
    notice_light: float = 0.825  # x peripheral: a light failure outside the focus
    notice_scale: float = 0.16  # x peripheral: a scale failure outside the focus
    periph_load: float = 0.21  # peripheral glances (resman) fall by this share per unit of W
    sysmon_load: float = 0.8  # peripheral noticing of sysmon failures falls by this share per unit of W
    resman_glance: float = 0.35  # x peripheral: a glance at the tanks outside the focus
    resman_dev: float = 242.0  # tank deviation from 2500 (units) at which resman becomes urgent, at moderate W ...
    resman_dev_load: float = 1000.0  # ... plus this per unit of W above resman_dev_w0 (busy: larger drifts pass)
    resman_dev_w0: float = 0.8
    resman_dev_under: float = 154.0  # ... plus this per unit of W below resman_dev_wu (underload: a bored operator)
    resman_dev_wu: float = 0.55
    resman_awake_w: float = 0.32  # below this W glances at the tanks thin out in proportion (0: never)
    resman_band: float = 235.0  # the operator's pump hysteresis around 2500 (units), before skill and load
    hear: float = 0.97  # an own prompt is heard with hear - hear_load * W
    hear_load: float = 0.0
    comm_urgency: float = 5.0  # urgency of a heard prompt once it can be answered (comm_heard_s)
    comm_heard_s: float = 6.0  # the prompt's frequency has been heard this long after its onset (the audio lasts 8 s)
    comm_ready_s: float = 0.0  # reaction time after that before answering (x response-time scale)
    slip: float = 0.026  # chance to aim at a wrong frequency: slip + slip_load * max(W - 0.5, 0)
    slip_load: float = 0.227
    tune_load: float = 1.1  # tuning speed divides by 1 + tune_load * max(W - 0.5, 0)
    # tracking control
    track_gain: float = 0.073  # joystick deflection per px of error, in focus
    track_gain_load: float = 1.362  # the gain divides by 1 + track_gain_load * max(W - track_w0, 0)
    track_w0: float = 0.4
    track_periph: float = 0.35  # gain share while another task is in focus
    track_noise: float = 0.045  # motor noise sd (deflection) at W = 0 ...
    track_noise_load: float = 0.318  # ... plus this per unit of W
    track_urgent: float = 0.38  # tracking urgency = error / (target radius within the two bounds below) - track_urgent
    track_urgent_px: float = 12.0
    track_urgent_max_px: float = 40.0  # a wide target circle is not left to drift to its edge
    sysmon_rt_s: float = 1.109  # median time from noticing a failure to the key press (x response-time scale)
    sysmon_rt_sigma: float = 0.35  # its log-normal spread
    scan_sysmon: float = 0.839  # chance per second with nothing urgent to look over the gauges (focus sysmon)
    out_of_loop_s: float = 0.0  # after automation hands a task back, the operator ignores it this long
    resman_out_of_loop_s: float = 24.265  # the same for resource management alone (the larger of the two applies)
    sysmon_rt_load: float = 0.494  # sysmon presses stretch by 1 + this * max(W - 0.3, 0)
    vigil_per_min: float = 0.065  # vigilance decrement: sysmon noticing divides by 1 + (this * minutes on task) ** vigil_power
    vigil_rt_per_min: float = 0.045  # ... and sysmon presses stretch by 1 + this * minutes on task
    vigil_power: float = 1.5
    vigil_full_w: float = 0.858  # the decrement's term scales by min(W / this, 1): smaller in underload (0: off)
    resman_shed: float = 0.7  # overload: glances at the tanks fall by up to this share as W goes from ...
    resman_shed_w0: float = 0.75  # ... this to resman_shed_w1 (task shedding)
    resman_shed_w1: float = 1.0
    # automation's costs to the operator (issue 33)
    sysmon_ool_s_per_min: float = 6.0  # return to manual: sysmon failures go unnoticed this long per minute automated ...
    tracking_ool_s_per_min: float = 4.0  # ... tracking is left uncontrolled this long per minute automated ...
    resman_ool_s_per_min: float = 0.0  # ... (resman keeps its fixed resman_out_of_loop_s)
    ool_max_s: float = 20.0  # ... at most this long, ...
    ool_base_s: float = 2.0  # ... and sysmon and tracking at least this long after any handback (re-acquiring the task)
    auto_switch_s: float = 1.0  # a change of automation interrupts the operator this long (mode change)
    auto_switch_w: float = 0.0  # ... and adds this to the latent workload (reorienting; 0.05 until the eighth calibration)
    # hidden operator state that task demand does not drive (issue 33): W = demand-driven part + drift; boredom
    drift_tau_s: float = 240.0  # arousal/fatigue drift: an Ornstein-Uhlenbeck process with this time constant ...
    drift_sd: float = 0.2  # ... and this stationary sd (x the participant's drift_scale)
    bored_w: float = 0.45  # a task automated while the demand-driven workload is below this ...
    bored_per_min: float = 0.12  # ... raises boredom by this per minute (x the participant's boredom) ...
    bored_tau_s: float = 480.0  # ... and boredom decays with this time constant otherwise
    bored_max: float = 0.5  # (the eighth calibration; 0.08, 180 s and 0.35 before)
    bored_slow: float = 1.0  # boredom b divides sysmon noticing and stretches response times by 1 + this * b
    bored_all: float = 2.0  # ... and divides tracking's control gain and the glances at the tanks by 1 + this * b
    # overload beyond the workload red line (issue 33, margins): a second is lost (no key press, toggle, radio
    # action or joystick input) with probability min(overload_gain * max(W - overload_w, 0), overload_max)
    # (chosen on the README's 19 among 6 settings, 2026-12-21; 0 gain = the sixth calibration's operator)
    overload_w: float = 1.2
    overload_gain: float = 1.0
    overload_max: float = 0.6
    # drowsiness (ninth calibration, issue 33): a hidden OU process F, neither driven by demand nor part of W,
    # adds fatigue_lapse * max(F, 0) to the chance of a lost second (same cap); physiology shows it
    fatigue_tau_s: float = 600.0
    fatigue_sd: float = 0.0  # x the participant's fatigue_scale (0: the eighth calibration's operator)
    fatigue_lapse: float = 0.0
    fatigue_redline: float = 0.0  # ... and lowers the red line overload_w by this x F (Hancock & Warm 1989)
    # ambient noise (twelfth calibration, issue 33; off: noise_rate_per_min 0): loud episodes in the room, which
    # neither the task drives nor its state shows, mask the comms audio (Szalma & Hancock 2011: noise impairs
    # auditory and communication tasks most); the physio microphone hears them, and speech gets louder (Lombard)
    noise_rate_per_min: float = 0.0  # onsets of a loud episode per quiet minute (Poisson) ...
    noise_dur_s: float = 60.0  # ... each lasting an exponential time of this mean (s) ...
    noise_db: float = 15.0  # ... at this level above the room's own (dB(A))
    noise_hear: float = 0.0  # while it is loud an own prompt is heard with this much less chance ...
    noise_slip: float = 0.0  # ... and a heard one is aimed at a wrong frequency with this much more


#: The current calibration (the eighth, issue 33, 2026-12-21: the sixth's 13 constants refitted after
#: automation's costs and the hidden state, the seventh's overload beyond the red line, and the eighth's
#: boredom for every task (bored_all) with a cheaper switch; docs/matb-calibration.md). The ninth's
#: drowsiness (``fatigue_*``) is off: tried and not adopted.
CALIBRATED = OperatorParams()


def with_settings(settings: list[str], base: OperatorParams = CALIBRATED) -> OperatorParams:
    """``base`` with ``name=value`` settings (a bench's ``--set``); ValueError naming a bad one."""
    fields = OperatorParams.__dataclass_fields__
    changes = {}
    for item in settings:
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            raise ValueError(f"--set {item!r}: expected name=value with name an OperatorParams field")
        try:
            changes[name] = float(value) if fields[name].type in (float, "float") else int(value)
        except ValueError:
            raise ValueError(f"--set {name}: {value!r} is not a number") from None
    return replace(base, **changes)
