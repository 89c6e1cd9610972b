"""Headroom of the physio bench's threshold rule: the rule driven by the TRUE target against the task-only rule.

Uses bench/matb_physio_value.py's functions: the task-only model and its theta are fitted as there
(``--fit`` participants, ids 500-518, seed 3); the oracle thresholds the true target
(``info["latent_workload"]``, or W + max(drowsiness, 0) for ``--target strain``), its theta chosen
on the same fit sessions from the same quantile grid of the true target. Both are played on the
README's 19 (ids 100-118, seed 0) with common random numbers; prints oracle - task with its paired
SE. No physiological rule can beat the task rule by more than this in the same form.

    python bench/matb_physio_headroom.py [--target workload|strain] [--set NAME=VALUE ...]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import matb_physio_value as b

from rlformulate.envs.matb.calibration import session_seeds
from rlformulate.envs.matb.operator_params import with_settings

QS = (0.3, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95)


def play_true(theta, pid, seed, params, target, gamma=0.99, release=0.05):
    """(return, discounted) of the threshold rule on the true target (hysteresis as the bench's)."""
    return b.play_threshold(lambda _obs, info: b.target_of(info, target), theta, pid, seed, gamma, release, params)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", default="workload", choices=("workload", "strain"))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args(argv)
    try:
        params = with_settings(args.set)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    fit, ev = session_seeds(19, 3, 500), session_seeds(19, 0, 100)
    x, w, _ = b.log_sessions(fit, params=params, target=args.target)
    cols = b.TASK_IDX
    model = b._model().fit(x[:, cols], w)
    th = np.quantile(model.predict(x[:, cols]), QS)
    scores = [np.mean([b.play_rule(model, cols, t, p, s, params=params)[0] for p, s in fit]) for t in th]
    t_task = th[int(np.argmax(scores))]
    task = np.array([b.play_rule(model, cols, t_task, p, s, params=params) for p, s in ev])
    thetas = np.quantile(w, QS)
    scores = [np.mean([play_true(t, p, s, params, args.target)[0] for p, s in fit]) for t in thetas]
    t_true = thetas[int(np.argmax(scores))]
    oracle = np.array([play_true(t_true, p, s, params, args.target) for p, s in ev])
    for j, m in enumerate(("return", "discounted")):
        d = oracle[:, j] - task[:, j]
        se = d.std(ddof=1) / math.sqrt(len(d))
        print(f"{args.target} {args.set}: oracle theta {t_true:.3f}, task theta {t_task:.3f}; oracle - task, {m}: "
              f"{d.mean():.1f} (paired SE {se:.1f}, {d.mean() / se:+.1f} SE)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
