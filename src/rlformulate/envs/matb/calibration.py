"""The simulator measured against the paper: its rule-based (RB) row and the agents' true returns.

``PAPER_RB`` holds the RB row of the paper's table "Individual task performance in NASA MATB-II"
(mean (SD) over 19 participants, per condition and overall; comms has no UL cell).
``run_session`` plays one default session (OL-UL-OL-NL-UL-NL-OL, 7.5-min blocks) of one
simulated participant with one agent and returns its ``metrics.SessionMetrics`` values and its
r3 return. ``calibration_table`` compares simulated participants with ``PAPER_RB`` cell by cell: the relative
error against the +-25 % tolerance, and, because both sides are means of few participants, the
difference in units of its standard error (the simulated mean's and the paper's, ``PAPER_N`` = 19).
``bench/matb_calibration.py`` prints both.

The simulated operator's constants (an ``operator_params.OperatorParams`` record; ``run_session``
takes one as ``operator_params``, default ``CALIBRATED``) are fitted to ``PAPER_RB``; their five
calibrations, and each changed constant's values and why, are in docs/matb-calibration.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from rlformulate.envs.matb.operator_params import CALIBRATED, OperatorParams

__all__ = ["AGENTS", "CONSTANT_AGENTS", "PAPER_N", "PAPER_RB", "SessionResult", "calibration_table", "run_session", "session_seeds"]

#: metric -> condition -> (mean, sd) of the paper's RB row.
PAPER_RB: dict[str, dict[str, tuple[float, float]]] = {
    "tracking_rmse_px": {"UL": (18.48, 3.79), "NL": (24.28, 4.37), "OL": (31.86, 7.34), "overall": (26.18, 4.65)},
    "sysmon_response_s": {"UL": (8.62, 23.32), "NL": (17.59, 12.13), "OL": (11.89, 7.04),
                          "overall": (12.36, 6.70)},
    "sysmon_failure_pct": {"UL": (5.26, 12.49), "NL": (14.82, 9.08), "OL": (20.15, 14.24),
                           "overall": (19.45, 13.26)},
    "resman_failure_pct": {"UL": (6.28, 5.19), "NL": (1.58, 3.46), "OL": (6.88, 8.01), "overall": (5.41, 5.15)},
    "comms_response_s": {"NL": (12.29, 2.77), "OL": (14.95, 3.08), "overall": (14.57, 2.81)},
    "comms_failure_pct": {"NL": (15.31, 12.88), "OL": (25.92, 16.95), "overall": (24.40, 15.02)},
}
#: Participants behind each ``PAPER_RB`` mean (the online study's 19).
PAPER_N = 19
#: Agents ``run_session`` knows: the paper's rule-based agent, no automation, uniform random.
AGENTS: tuple[str, ...] = ("rb", "none", "random")
#: Constant policies ``run_session`` also knows: always automate one task (actions 1-4).
CONSTANT_AGENTS: tuple[str, ...] = ("always_sysmon", "always_tracking", "always_resman", "always_comm")


@dataclass
class SessionResult:
    participant: int
    agent: str
    values: dict[tuple[str, str], float]  # (condition, metric) -> value
    ret: float  # undiscounted r3 return
    discounted: float  # r3 return discounted with gamma from the first decision


def session_seeds(n: int, seed: int = 0, first_participant: int = 100) -> list[tuple[int, int]]:
    """``(participant, session seed)`` of ``n`` participants, drawn the way the collector does
    (``np.random.default_rng([seed, 0xA7B])``, consecutive ids). Ids start at 100 by default so
    the calibration sample is not the collector's participants 0-8."""
    rng = np.random.default_rng([seed, 0xA7B])
    return [(first_participant + i, int(rng.integers(2**31))) for i in range(n)]


def run_session(participant: int, session_seed: int, agent: str, gamma: float = 0.99,
                block_s: float | None = None, operator_params: OperatorParams = CALIBRATED) -> SessionResult:
    """One default session of ``participant`` with ``agent`` (``AGENTS``); the same
    ``session_seed`` gives every agent the same events (common random numbers). ``operator_params``
    are the simulated operator's constants (default: the calibrated record)."""
    from rlformulate.envs.matb import MATBEnv, SessionMetrics, rule_based_action

    if agent not in AGENTS + CONSTANT_AGENTS:
        raise ValueError(f"agent {agent!r}: use one of {', '.join(AGENTS + CONSTANT_AGENTS)}")
    constant = 1 + CONSTANT_AGENTS.index(agent) if agent in CONSTANT_AGENTS else 0
    env = MATBEnv(participant=participant, operator_params=operator_params,
                  **({} if block_s is None else {"block_s": block_s}))
    obs, _ = env.reset(seed=session_seed)
    pick = np.random.default_rng([session_seed, 0xAC7])
    metrics, ret, disc, k, trunc = SessionMetrics(), 0.0, 0.0, 0, False
    while not trunc:
        a = (rule_based_action(obs) if agent == "rb" else int(pick.integers(5)) if agent == "random"
             else constant)
        obs, r, _, trunc, info = env.step(a)
        metrics.add(info, a)
        ret += r
        disc += gamma ** k * r
        k += 1
    values = {(row["condition"], row["metric"]): row["value"] for row in metrics.rows()}
    return SessionResult(participant, agent, values, ret, disc)


def calibration_table(results: Iterable[SessionResult], tolerance: float = 0.25) -> list[dict]:
    """One row per ``PAPER_RB`` cell: the simulated mean (sd) over sessions, the paper's, the
    relative error ``sim / paper - 1`` and whether it is within ``tolerance`` (``pass``).

    Each row also has the standard errors of both means (``sim_se`` = sd / sqrt(n), ``paper_se``
    = the paper's sd / sqrt(``PAPER_N``)), ``z`` = (sim - paper) / sqrt(sim_se^2 + paper_se^2),
    ``consistent`` = ``|z| <= 2`` (the two means are within sampling error of each other), and
    ``band_se`` = the tolerance band's half-width in units of ``sim_se``: below about 2, whether
    the cell passes at this sample size is largely a matter of which participants were drawn.
    """
    results = list(results)
    rows = []
    for metric, cells in PAPER_RB.items():
        for cond, (p_mean, p_sd) in cells.items():
            v = np.array([r.values[(cond, metric)] for r in results], dtype=float)
            v = v[~np.isnan(v)]
            mean = float(v.mean()) if len(v) else math.nan
            sd = float(v.std(ddof=1)) if len(v) > 1 else math.nan
            rel = mean / p_mean - 1.0
            sim_se = sd / math.sqrt(len(v)) if len(v) > 1 else math.nan
            paper_se = p_sd / math.sqrt(PAPER_N)
            z = (mean - p_mean) / math.sqrt(sim_se ** 2 + paper_se ** 2)
            rows.append({"metric": metric, "condition": cond, "sim_mean": mean, "sim_sd": sd, "n": len(v),
                         "paper_mean": p_mean, "paper_sd": p_sd, "rel_error": rel,
                         "pass": bool(abs(rel) <= tolerance),
                         "sim_se": sim_se, "paper_se": paper_se, "z": z, "consistent": bool(abs(z) <= 2.0),
                         "band_se": math.nan if math.isnan(sim_se) else (
                             tolerance * abs(p_mean) / sim_se if sim_se > 0 else math.inf)})
    return rows
