"""What knowing the room is worth (twelfth calibration, ambient noise): RB, and RB that automates comms at a pending prompt while the room is loud.

The loud room is read off ``info["ambient_noise_db"]`` of the last step (an oracle: no model,
no physiology), so this is the headroom of the mechanism for one rule, not what a rule on
features gets (bench/matb_physio_value.py ``--comms`` measures that). Plays the README's 19
participants (``session_seeds(19, 0, 100)``) with common random numbers and prints both mean
returns and the paired difference with its paired SE, undiscounted and discounted (gamma 0.99).

    python bench/matb_noise_headroom.py [--every] NAME=VALUE ...   (OperatorParams fields, e.g. noise_rate_per_min=0.5)

``--every`` automates comms at *every* pending prompt instead, loud or quiet: the task-only rule
that the physio bench's comms part finds best (no oracle).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from rlformulate.envs.matb import FEATURES, MATBEnv, rule_based_action
from rlformulate.envs.matb.calibration import session_seeds
from rlformulate.envs.matb.operator import TASKS
from rlformulate.envs.matb.operator_params import with_settings

PENDING = FEATURES.index("comm_prompt_pending")
COMM = 1 + TASKS.index("comm")


def play(pid: int, seed: int, params, oracle: bool, gamma: float = 0.99, every: bool = False) -> tuple[float, float]:
    """(return, discounted return) of RB, or of RB with comms automated at a pending prompt in a loud room
    (``every``: at every pending prompt)."""
    env = MATBEnv(participant=pid, operator_params=params)
    obs, info = env.reset(seed=seed)
    ret = disc = 0.0
    k, trunc, loud = 0, False, 0.0
    while not trunc:
        a = rule_based_action(obs)
        if oracle and obs[PENDING] > 0.5 and (loud > 0 or every):
            a = COMM
        obs, r, _, trunc, info = env.step(a)
        loud = info["ambient_noise_db"]
        ret += r
        disc += gamma ** k * r
        k += 1
    return ret, disc


def main(argv: list[str]) -> int:
    every = "--every" in argv
    argv = [a for a in argv if a != "--every"]
    try:
        params = with_settings(argv)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    started = time.perf_counter()
    rows = np.array([(*play(pid, seed, params, False), *play(pid, seed, params, True, every=every))
                     for pid, seed in session_seeds(19, 0, 100)])
    print(" ".join(argv) or "(defaults)", f"RB {rows[:, 0].mean():.1f}, RB + comms {'at every prompt' if every else 'when loud'} {rows[:, 2].mean():.1f}")
    for name, j in (("return", 0), ("discounted", 1)):
        d = rows[:, 2 + j] - rows[:, j]
        se = float(d.std(ddof=1) / math.sqrt(len(d)))
        print(f"{name}: {d.mean():+.2f} (paired SE {se:.2f}, {d.mean() / se if se else 0.0:+.1f} SE)")
    print(f"{time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
