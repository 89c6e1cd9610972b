"""Ambient noise (twelfth calibration, issue 33): loud episodes in the room mask the comms audio; only the
physio microphone shows them."""

from dataclasses import replace

import numpy as np
import pytest

from rlformulate.envs.matb import FEATURE_GROUPS, FEATURES, MATBEnv
from rlformulate.envs.matb.operator import Participant
from rlformulate.envs.matb.operator_params import CALIBRATED
from rlformulate.envs.matb.physiology import LOMBARD_DB_PER_DB, SIGNALS, PhysiologySimulator

DEMAND = (0.2, 0.2, 0.2, 0.2)


def _operator_and_tasks(params, pid=0, seed=5):
    env = MATBEnv(participant=pid, operator_params=params)
    env.reset(seed=seed)
    u = env.unwrapped
    return u.op, u.cm


def test_loud_episodes_follow_their_rates_from_a_stream_of_their_own():
    """Each quiet second an episode begins with 1/60 (1 per minute), each loud second it ends with 1/30:
    the stationary share of loud seconds is (1/60) / (1/60 + 1/30) = 1/3, and episodes last 30 s on average."""
    params = replace(CALIBRATED, noise_rate_per_min=1.0, noise_dur_s=30.0, noise_db=12.0)
    op, _ = _operator_and_tasks(params)
    levels = []
    for _ in range(60_000):
        op.end_second(DEMAND, -1)
        levels.append(op.ambient_db)
    levels = np.array(levels)
    assert set(np.unique(levels)) == {0.0, 12.0}
    assert (levels > 0).mean() == pytest.approx(1 / 3, abs=0.03)
    starts = np.flatnonzero(np.diff((levels > 0).astype(int)) == 1)
    assert (levels > 0).sum() / len(starts) == pytest.approx(30.0, rel=0.15)
    # its own stream: the drift (and so W) is the same with the noise on or off
    quiet, _ = _operator_and_tasks(CALIBRATED)
    loud, _ = _operator_and_tasks(params)
    for _ in range(300):
        quiet.end_second(DEMAND, -1)
        loud.end_second(DEMAND, -1)
    assert loud.drift == quiet.drift and loud.W == quiet.W and quiet.ambient_db == 0.0


def test_a_prompt_in_a_loud_room_is_not_heard():
    """hear 0.97 and noise_hear 0.97: while loud an own prompt is heard with chance 0.97 - 0.97 = 0; in a quiet
    room with 0.97 (all 20 seeds' draws fall below it here)."""
    params = replace(CALIBRATED, hear=0.97, hear_load=0.0, noise_hear=0.97)
    heard = {}
    for room in (0.0, 15.0):
        heard[room] = 0
        for seed in range(20):
            op, cm = _operator_and_tasks(params, seed=seed)
            op.ambient_db = room
            cm.start_prompt(100.0, own=True, radio=1, offset_tenths=55)
            op._hear(cm, 100.0, 0.5)
            heard[room] += op._responding
    assert heard == {0.0: 20, 15.0: 0}


def test_a_heard_prompt_slips_more_in_a_loud_room():
    """noise_slip 0.974 on slip 0.026 (slip_load 0): a prompt heard in a loud room is always aimed at a wrong frequency."""
    params = replace(CALIBRATED, hear=1.0, hear_load=0.0, slip=0.026, slip_load=0.0, noise_slip=0.974)
    for seed in range(10):
        op, cm = _operator_and_tasks(params, seed=seed)
        op.ambient_db = 15.0
        cm.start_prompt(100.0, own=True, radio=1, offset_tenths=55)
        op._hear(cm, 100.0, 0.5)
        assert op._responding and op._answer[1] != cm.prompt[2]


def test_the_microphone_hears_the_room_and_speech_gets_louder():
    """The same draws with and without 10 dB of ambient noise: the noise channel is 10 dB higher, speech
    intensity LOMBARD_DB_PER_DB * 10 = 4 dB, every other signal the same."""
    person = Participant.draw(3)
    a = PhysiologySimulator(person, np.random.default_rng(1)).generate(np.full(30, 0.5), np.zeros(30))
    b = PhysiologySimulator(person, np.random.default_rng(1)).generate(np.full(30, 0.5), np.zeros(30),
                                                                       ambient=np.full(30, 10.0))
    diff = b - a
    assert diff[:, SIGNALS.index("noise")] == pytest.approx(10.0)
    assert diff[:, SIGNALS.index("intensity")] == pytest.approx(LOMBARD_DB_PER_DB * 10.0)
    others = [i for i, s in enumerate(SIGNALS) if s not in ("noise", "intensity")]
    assert np.array_equal(diff[:, others], np.zeros((30, len(others))))


def test_off_by_default_and_seen_only_in_the_physio_group():
    """Defaults: never loud. On: the episodes show in info and in noise_mean, and no task feature changes."""
    env = MATBEnv(participant=4)
    env.reset(seed=2)
    assert all(env.step(0)[4]["ambient_noise_db"] == 0.0 for _ in range(60))
    on = replace(CALIBRATED, noise_rate_per_min=2.0, noise_dur_s=60.0, noise_db=15.0)
    quiet, loud = MATBEnv(participant=4), MATBEnv(participant=4, operator_params=on)
    quiet.reset(seed=2)
    loud.reset(seed=2)
    noise_mean, task = FEATURES.index("noise_mean"), [FEATURES.index(f) for f in FEATURE_GROUPS["task"]]
    levels, gaps = [], []
    for _ in range(60):  # no comms effect (noise_hear = noise_slip = 0): the operator acts the same
        q, l = quiet.step(0)[0], loud.step(0)
        levels.append(l[4]["ambient_noise_db"])
        gaps.append(l[0][noise_mean] - q[noise_mean])
        assert np.array_equal(l[0][task], q[task])
    assert max(levels) == 15.0 and min(gaps) >= -1e-3
    # a 30 s window (6 steps) wholly inside an episode hears all of its 15 dB
    inside = [g for i, g in enumerate(gaps) if i >= 6 and min(levels[i - 6:i + 1]) > 0]
    assert inside and np.allclose(inside, 15.0, atol=1e-3)
