"""The operator's constants as a value (envs.matb.operator_params): frozen, the calibration
unchanged by the move from class attributes (issue 31), and threaded through env and calibration."""

from dataclasses import FrozenInstanceError, fields, replace

import pytest

from rlformulate.envs.matb import MATBEnv, make_env
from rlformulate.envs.matb.calibration import run_session
from rlformulate.envs.matb.operator_params import CALIBRATED, OperatorParams


def test_operator_params_are_frozen():
    with pytest.raises(FrozenInstanceError):
        CALIBRATED.vigil_per_min = 0.0
    variant = replace(CALIBRATED, vigil_per_min=0.0)
    assert variant.vigil_per_min == 0.0 and CALIBRATED.vigil_per_min == 0.065  # a new value; the record is as it was


def test_the_default_record_is_the_eighth_calibration():
    """The record at the eighth calibration (issue 33): 49 constants of the fifth (the class attributes
    at 77c0ee9, 13 of them refitted in the sixth), 14 new in the sixth (automation's costs, the hidden
    state), 3 in the seventh (overload beyond the red line) and 1 in the eighth (``bored_all``; the
    eighth also refitted auto_switch_s, auto_switch_w, bored_per_min, bored_tau_s and bored_max). The
    ninth (2026-12-21) added the hidden drowsiness's 4 (``fatigue_*``), off (``fatigue_sd`` 0): not adopted.
    The twelfth added ambient noise's 5 (``noise_*``), off (``noise_rate_per_min`` 0)."""
    assert OperatorParams() == CALIBRATED and len(fields(OperatorParams)) == 76
    assert (CALIBRATED.noise_rate_per_min, CALIBRATED.noise_hear, CALIBRATED.noise_slip) == (0.0, 0.0, 0.0)
    assert (CALIBRATED.fatigue_sd, CALIBRATED.fatigue_lapse, CALIBRATED.fatigue_redline) == (0.0, 0.0, 0.0)
    assert (CALIBRATED.overload_w, CALIBRATED.overload_gain, CALIBRATED.overload_max) == (1.2, 1.0, 0.6)
    assert (CALIBRATED.tau_s, CALIBRATED.automated_residual, CALIBRATED.rt_load) == (15.0, 0.2, 2.25)
    assert (CALIBRATED.notice_focus, CALIBRATED.sysmon_rt_s, CALIBRATED.scan_sysmon) == (0.8, 1.109, 0.839)
    assert (CALIBRATED.resman_dev, CALIBRATED.resman_dev_load, CALIBRATED.resman_dev_wu) == (242.0, 1000.0, 0.55)
    assert (CALIBRATED.sysmon_ool_s_per_min, CALIBRATED.ool_base_s, CALIBRATED.auto_switch_s) == (6.0, 2.0, 1.0)
    assert (CALIBRATED.drift_sd, CALIBRATED.drift_tau_s, CALIBRATED.bored_per_min) == (0.2, 240.0, 0.12)
    assert (CALIBRATED.auto_switch_w, CALIBRATED.bored_tau_s, CALIBRATED.bored_max, CALIBRATED.bored_all) == (0.0, 480.0, 0.5, 2.0)
    assert (CALIBRATED.vigil_per_min, CALIBRATED.vigil_full_w, CALIBRATED.resman_out_of_loop_s) == (0.065, 0.858, 24.265)
    assert CALIBRATED.track_urgent_max_px == 40.0 and CALIBRATED.out_of_loop_s == 0.0
    assert CALIBRATED.tune_tenths_per_s == 20 and isinstance(CALIBRATED.tune_tenths_per_s, int)


def test_a_short_session_is_bit_for_bit_the_eighth_calibrations():
    """``run_session(3, 12345, agent, block_s=60.0)`` at the eighth calibration (issue 33; the numbers
    of 77c0ee9 changed with OpenMATB's automation, its costs, the hidden state and the new r3
    weights, and RB's and random's again with the eighth's cheaper switch and boredom; no
    automation's are the sixth's): the same random draws give exactly the same numbers (``==``)."""
    rb = run_session(3, 12345, "rb", block_s=60.0)
    assert (rb.ret, rb.discounted) == (692.2252653488794, 448.3686685430882)
    assert rb.values[("overall", "tracking_rmse_px")] == 19.340512494995576
    assert rb.values[("overall", "sysmon_response_s")] == 4.109999999999998
    assert rb.values[("overall", "resman_failure_pct")] == 0.0
    assert rb.values[("NL", "comms_response_s")] == 12.300000000000011
    rnd = run_session(3, 12345, "random", block_s=60.0)
    assert (rnd.ret, rnd.discounted) == (477.87336515068216, 303.0983163367038)
    assert rnd.values[("overall", "tracking_rmse_px")] == 26.807392716458686
    none = run_session(3, 12345, "none", block_s=60.0, operator_params=CALIBRATED)
    assert (none.ret, none.discounted) == (735.0828768839599, 470.03129918962577)


def test_the_env_and_run_session_pass_the_record_to_the_operator():
    slow = replace(CALIBRATED, sysmon_rt_s=2.5)
    env = MATBEnv(schedule=[("NL", 30)], participant=1, operator_params=slow)
    env.reset(seed=0)
    assert env.op.params is slow
    wrapped = make_env(schedule=[("NL", 30)], participant=1, operator_params=slow)
    wrapped.reset(seed=0)
    assert wrapped.unwrapped.op.params is slow
    assert MATBEnv().operator_params is CALIBRATED
    with pytest.raises(TypeError, match="OperatorParams"):
        MATBEnv(operator_params={"vigil_per_min": 0.0})
    base = run_session(3, 12345, "none", block_s=60.0)
    varied = run_session(3, 12345, "none", block_s=60.0, operator_params=replace(CALIBRATED, tau_s=5.0))
    assert varied.ret != base.ret


def test_the_seventh_calibration_is_the_eighth_with_its_old_values():
    """The eighth calibration only adds ``bored_all`` and changes five values: with ``bored_all=0`` and the
    seventh's ``auto_switch_s``, ``auto_switch_w``, ``bored_per_min``, ``bored_tau_s`` and ``bored_max`` the
    session is the seventh calibration's bit for bit (its pinned numbers, ``==``)."""
    seventh = replace(CALIBRATED, auto_switch_s=1.5, auto_switch_w=0.05, bored_per_min=0.08, bored_tau_s=180.0,
                      bored_max=0.35, bored_all=0.0)
    rb = run_session(3, 12345, "rb", block_s=60.0, operator_params=seventh)
    assert (rb.ret, rb.discounted) == (711.656337541085, 458.1794195988717)
    rnd = run_session(3, 12345, "random", block_s=60.0, operator_params=seventh)
    assert (rnd.ret, rnd.discounted) == (478.67228949784436, 300.4540157094427)


def test_with_settings_builds_a_variant_and_names_a_bad_field():
    from rlformulate.envs.matb.operator_params import with_settings

    v = with_settings(["fatigue_sd=0.3", "tune_tenths_per_s=10"])
    assert v == replace(CALIBRATED, fatigue_sd=0.3, tune_tenths_per_s=10) and isinstance(v.tune_tenths_per_s, int)
    with pytest.raises(ValueError, match="no_such"):
        with_settings(["no_such=1"])
    with pytest.raises(ValueError, match="fatigue_sd"):
        with_settings(["fatigue_sd=abc"])
