"""What physiology tells about the MATB-II operator beyond the task state, and what that is worth.

1. **Information.** Logs sessions of the collector's behaviour policy (the rule-based agent,
   epsilon = 0.2) on ``--fit`` participants and fits, by ridge regression with
   participant-grouped 5-fold cross-validation, the latent workload (``info["latent_workload"]``
   at each observation) from the task features alone and from task + physio features. Prints
   both cross-validated R^2 and physio's share of the variance the task model leaves,
   ``1 - SSE(task+physio) / SSE(task)`` (out of fold).
2. **Value.** Rules of one form, "automate the task farthest from the engaged one (as RB)
   while the predicted workload is at least theta (hysteresis: an active automation stays on
   down to theta - 0.05, as RB's does), else nothing", with the workload predicted
   from task features only or from task + physio (models fitted on all ``--fit`` sessions).
   theta is chosen per model on the ``--fit`` participants (a grid of quantiles of the
   prediction, every 0.05 from 0.30 to 0.95) by mean true r3 return, smoothed over the grid (the
   mean of each point and its ``--smooth`` neighbours on either side: neighbouring thresholds
   differ by less than their noise, so a plain argmax jumps between them); the two chosen rules are then played on the evaluation
   participants (``session_seeds(--participants, --seed, --first-id)``, the README's 19 by
   default) with common random numbers, and the paired difference physio - task is printed
   with its paired SE (undiscounted and discounted, gamma 0.99).

    python bench/matb_physio_value.py [--fit 38 --fit-seed 3 --fit-first-id 500] [--participants 19 --seed 0 --first-id 100]
        [--quantiles 0.30,0.35,...] [--smooth 1] [--target workload|strain] [--set NAME=VALUE ...]

The tenth calibration's and earlier runs (docs/matb-calibration.md) chose theta on 19 fit
participants from 7 quantiles by plain argmax: ``--fit 19 --quantiles
0.3,0.45,0.55,0.65,0.75,0.85,0.95 --smooth 0`` reproduces them.

``--target strain`` (ninth calibration) makes both rules threshold W + max(F, 0), F the hidden
drowsiness (``OperatorParams.fatigue_*``), the operator's need of automation rather than its load.

``--comms`` (twelfth calibration, ambient noise: ``OperatorParams.noise_*``) gives the form a second
part, the same for both rules: while an own prompt is pending (``comm_prompt_pending``), automate
communications if the model's predicted chance that the room is loud (``info["ambient_noise_db"] > 0``,
ridge on the same columns, fitted on the ``--fit`` sessions) is at least theta_c, else the workload
part decides. theta_c is chosen per model after theta, on the fit participants, from the same
quantiles of its prediction and "never" (the workload rule alone), by the same smoothed mean return.

    python bench/matb_physio_value.py --comms --set noise_rate_per_min=0.5 --set noise_dur_s=60 --set noise_hear=0.6
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
from sklearn.linear_model import Ridge
from sklearn.model_selection import GroupKFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from rlformulate.envs.matb import (
    FARTHEST_TASK,
    FEATURE_GROUPS,
    FEATURES,
    MATBEnv,
    rule_based_action,
)
from rlformulate.envs.matb.calibration import session_seeds
from rlformulate.envs.matb.operator import TASKS
from rlformulate.envs.matb.operator_params import CALIBRATED, with_settings

TASK_IDX = [FEATURES.index(f) for f in FEATURE_GROUPS["task"]]
PHYSIO_IDX = [FEATURES.index(f) for f in FEATURE_GROUPS["physio"]]
ENGAGED_IDX = [FEATURES.index(f"engaged_{k}") for k in TASKS]
AUTO_IDX = [FEATURES.index(f"auto_{k}") for k in TASKS]
PENDING_IDX = FEATURES.index("comm_prompt_pending")


def target_of(info, target="workload"):
    """What the rules predict: the latent workload, or ``strain`` = W + max(drowsiness, 0)."""
    w = info["latent_workload"]
    return w + max(info["fatigue"], 0.0) if target == "strain" else w


def log_sessions(seeds, epsilon=0.2, params=CALIBRATED, target="workload", loud=None):
    """(X (n, features), target (n,), participant (n,)) of epsilon-greedy RB sessions; with a list
    ``loud``, whether the room was loud at each step is appended to it."""
    xs, ws, ps = [], [], []
    for pid, seed in seeds:
        env = MATBEnv(participant=pid, operator_params=params)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng([seed, 0xE95])
        trunc = False
        while not trunc:
            a = int(rng.integers(5)) if rng.random() < epsilon else rule_based_action(obs)
            obs, _, _, trunc, info = env.step(a)
            xs.append(obs.astype(np.float64))
            ws.append(target_of(info, target))
            ps.append(pid)
            if loud is not None:
                loud.append(float(info["ambient_noise_db"] > 0.0))
    return np.array(xs), np.array(ws), np.array(ps)


def _model():
    return make_pipeline(StandardScaler(), Ridge(alpha=1.0))


def information(x, w, groups, folds=5):
    """Cross-validated (participant-grouped) R^2 of task-only and task+physio ridge models."""
    cols = {"task": TASK_IDX, "task+physio": TASK_IDX + PHYSIO_IDX}
    pred = {k: np.zeros_like(w) for k in cols}
    for train, test in GroupKFold(n_splits=folds).split(x, w, groups):
        for k, c in cols.items():
            pred[k][test] = _model().fit(x[train][:, c], w[train]).predict(x[test][:, c])
    sst = float(((w - w.mean()) ** 2).sum())
    sse = {k: float(((w - p) ** 2).sum()) for k, p in pred.items()}
    return {"r2_task": 1 - sse["task"] / sst, "r2_task_physio": 1 - sse["task+physio"] / sst,
            "physio_share_of_task_residual": 1 - sse["task+physio"] / sse["task"], "n": len(w)}


def linear_form(model):
    """``(weights, bias)`` with ``model.predict(x) == x @ weights + bias`` for the scaler + ridge
    pipeline: one dot product per step instead of sklearn's per-call overhead."""
    scaler, ridge = model[0], model[-1]
    weights = ridge.coef_ / scaler.scale_
    return weights, float(ridge.intercept_ - scaler.mean_ @ weights)


def _linear(model, cols):
    weights, bias = linear_form(model)
    return lambda obs, _info=None: float(obs[cols].astype(np.float64) @ weights + bias)


def play_rule(model, cols, theta, pid, seed, gamma=0.99, release=0.05, params=CALIBRATED, comms=None):
    """(return, discounted return) of the threshold rule on one session; as RB's, with hysteresis:
    an active automation stays on down to ``theta - release``. ``comms``: ``(loud model, theta_c)``,
    the form's communications part (``--comms``), or None."""
    loud = None if comms is None else (_linear(comms[0], cols), comms[1])
    return play_threshold(_linear(model, cols), theta, pid, seed, gamma, release, params, loud)


def play_threshold(estimate, theta, pid, seed, gamma=0.99, release=0.05, params=CALIBRATED, loud=None):
    """The threshold rule of ``play_rule`` on any workload estimate ``estimate(obs, info) -> float``;
    ``loud``: ``(estimate of the chance that the room is loud, theta_c)`` or None."""
    env = MATBEnv(participant=pid, operator_params=params)
    obs, info = env.reset(seed=seed)
    ret = disc = 0.0
    k, trunc = 0, False
    while not trunc:
        wl = estimate(obs, info)
        if loud is not None and obs[PENDING_IDX] > 0.5 and loud[0](obs, info) >= loud[1]:
            a = 1 + TASKS.index("comm")
        elif wl < (theta - release if obs[AUTO_IDX].max() > 0.5 else theta):
            a = 0
        else:
            engaged = obs[ENGAGED_IDX]
            if engaged.max() <= 0:
                auto = obs[AUTO_IDX]
                a = 1 + (int(np.argmax(auto)) if auto.max() > 0.5 else TASKS.index("tracking"))
            else:
                a = 1 + TASKS.index(FARTHEST_TASK[TASKS[int(np.argmax(engaged))]])
        obs, r, _, trunc, info = env.step(a)
        ret += r
        disc += gamma ** k * r
        k += 1
    return ret, disc


def choose(scores, smooth=1):
    """Index of the best grid point by the scores' moving mean over ``smooth`` neighbours on
    either side (fewer at the ends); ``smooth=0`` is the plain argmax. Ties go to the lower index."""
    scores = np.asarray(scores, dtype=float)
    n = len(scores)
    smoothed = [scores[max(0, i - smooth):i + smooth + 1].mean() for i in range(n)]
    return int(np.argmax(smoothed))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit", type=int, default=38, help="participants whose logged sessions fit the models")
    ap.add_argument("--fit-seed", type=int, default=3)
    ap.add_argument("--fit-first-id", type=int, default=500)
    ap.add_argument("--participants", type=int, default=19, help="evaluation participants")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first-id", type=int, default=100)
    ap.add_argument("--quantiles", default=",".join(f"{q:.2f}" for q in np.arange(0.30, 0.951, 0.05)),
                    help="the grid of thresholds, as quantiles of the model's prediction on the fit sessions")
    ap.add_argument("--smooth", type=int, default=1,
                    help="neighbours on either side in the fit scores' moving mean (0: plain argmax)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--target", default="workload", choices=("workload", "strain"),
                    help="what the rules predict: the latent workload W, or W + max(drowsiness, 0)")
    ap.add_argument("--comms", action="store_true",
                    help="the form's communications part: automate comms at a prompt when the room is predicted loud")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="an operator constant (OperatorParams field) other than the calibrated one; repeatable")
    args = ap.parse_args(argv)
    try:
        params = with_settings(args.set)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    started = time.perf_counter()
    fit_seeds = session_seeds(args.fit, args.fit_seed, args.fit_first_id)
    loud = [] if args.comms else None
    x, w, groups = log_sessions(fit_seeds, params=params, target=args.target, loud=loud)
    info = information(x, w, groups)
    print(f"{args.target} from features, {info['n']} logged steps of {args.fit} participants, "
          f"participant-grouped 5-fold CV: R2 task {info['r2_task']:.3f}, task+physio {info['r2_task_physio']:.3f}; "
          f"physio explains {info['physio_share_of_task_residual']:.3f} of the variance the task model leaves")
    out = {"information": info, "rules": {}}
    qs = [float(q) for q in args.quantiles.split(",")]
    evals = session_seeds(args.participants, args.seed, args.first_id)
    per = {}
    for name, cols in (("task", TASK_IDX), ("task+physio", TASK_IDX + PHYSIO_IDX)):
        model = _model().fit(x[:, cols], w)
        thetas = np.quantile(model.predict(x[:, cols]), qs)
        scores = [float(np.mean([play_rule(model, cols, th, p, s, params=params)[0] for p, s in fit_seeds])) for th in thetas]
        best = choose(scores, args.smooth)
        comms, rule = None, {}
        if args.comms:  # the communications part, chosen with theta fixed; "never" is the last grid point
            loud_model = _model().fit(x[:, cols], np.array(loud))
            pending = x[:, PENDING_IDX] > 0.5
            grid = [*np.quantile(loud_model.predict(x[pending][:, cols]), qs), math.inf]
            c_scores = [float(np.mean([play_rule(model, cols, thetas[best], p, s, params=params,
                                                 comms=(loud_model, th))[0] for p, s in fit_seeds])) for th in grid]
            c_best = choose(c_scores, args.smooth)
            comms = (loud_model, grid[c_best])
            rule = {"theta_c": grid[c_best], "comms_fit_scores": dict(zip([*map(str, qs), "never"], c_scores))}
            print(f"  {name} comms part: theta_c {grid[c_best]:.3f}, fit returns "
                  + ", ".join(f"{q}:{v:.0f}" for q, v in zip([*qs, "never"], c_scores)))
        res = np.array([play_rule(model, cols, thetas[best], p, s, params=params, comms=comms) for p, s in evals])
        per[name] = res
        out["rules"][name] = {"theta": float(thetas[best]), "quantile": qs[best],
                              "fit_scores": dict(zip(map(str, qs), scores)), **rule,
                              "ret_mean": float(res[:, 0].mean()), "disc_mean": float(res[:, 1].mean())}
        print(f"rule on {name}: theta {thetas[best]:.3f} (quantile {qs[best]}), fit returns "
              + ", ".join(f"{q}:{s:.0f}" for q, s in zip(qs, scores))
              + f"; on the {len(evals)} evaluation participants return {res[:, 0].mean():.1f}, "
              f"discounted {res[:, 1].mean():.2f}")
    for j, measure in enumerate(("return", "discounted")):
        d = per["task+physio"][:, j] - per["task"][:, j]
        se = float(d.std(ddof=1) / math.sqrt(len(d)))
        out[f"physio-task/{measure}"] = {"diff": float(d.mean()), "se_paired": se, "z": float(d.mean() / se)}
        print(f"physio rule - task rule, {measure}: {d.mean():.2f} (paired SE {se:.2f}, {d.mean() / se:+.1f} SE)")
    print(f"{time.perf_counter() - started:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
