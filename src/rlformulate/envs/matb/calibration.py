"""The simulator measured against the paper: its rule-based (RB) row and the agents' true returns.

``PAPER_RB`` holds the RB row of the paper's table "Individual task performance in NASA MATB-II"
(mean (SD) over 19 participants, per condition and overall; comms has no UL cell).
``run_session`` plays one default session (OL-UL-OL-NL-UL-NL-OL, 7.5-min blocks) of one
simulated participant with one agent and returns its ``metrics.SessionMetrics`` values and its
r3 return. ``calibration_table`` compares simulated participants with ``PAPER_RB`` cell by cell: the relative
error against the +-25 % tolerance, and, because both sides are means of few participants, the
difference in units of its standard error (the simulated mean's and the paper's, ``PAPER_N`` = 19).
``bench/matb_calibration.py`` prints both.

Operator constants (``operator.Operator``)
-----------------------------------------

Calibration (issue 19; ``bench/matb_calibration.py``, README "MATB-II calibration"). The
operator's constants are class attributes, fitted so that the rule-based agent with simulated
participants reproduces the paper's RB row of "Individual task performance in NASA MATB-II".
Before any calibration the operator was far better than the study's participants (system-monitoring
responses 3-4 s against 8.6-17.6 s, communications failures 3-4 % against 15-26 %, tracking flat at
about 19 px). A first calibration (seeded search on 8 participants) met 15 of the 22 cells; it could
not give the paper's slowest system-monitoring condition, NL (17.6 s against OL's 11.9 s): with
response times driven by workload alone NL was slower than OL in 7 of 310 random settings of the
sysmon constants, and never together with fewer failures than OL (the paper's pattern); with the
vigilance decrement in 46 of 170. The second adds a vigilance decrement (time on task: the study's
NL blocks come late, at minutes 22.5-30 and 37.5-45 of OL-UL-OL-NL-UL-NL-OL, on average 10 min
after its OL and UL blocks) and a resource-management out-of-the-loop delay, and was fitted by seeded
random and local searches, first on 6-12 of the README's 19 participants (ids 100-111), then on 19
others (``session_seeds(19, seed=1, first_participant=200)``); the last hand adjustments (SLIP,
SLIP_LOAD) were judged on the README's 19, which therefore are not a held-out sample: 18 of 22
cells there. The README also gives 19 fresh participants (ids 300-318, seed 2).
The third calibration (2026-12-20) adds the constants marked so and refits six others by a seeded
local search on the *population* means of 76 other participants (ids 800-875, ``session_seeds(76,
seed=7, first_participant=800)``), not on the README's 19; the shedding's upper end was then set by
hand so that no automation stays more than 5 SE below RB on the README's 19. Result: 20 of 22 cells
on the README's 19 (18 before), 19 of 22 on the fresh 19 (15 before).
The fourth (2026-12-20, one constant, ``TRACK_URGENT_MAX_PX``) was chosen over three samples at
once, the README's 19, the fresh 19 and 76 others (ids 600-675, seed 5), among caps of 28-45 px
and changes to the tracking gain's load curve, the slips' onset and the tank constants (each of
which lost a cell or the 5 SE margin on one sample): 21, 22 and 19 of 22 cells (20, 19, 19 before),
with tracking UL +8 to +13 % (+20 to +27 % before).
The fifth (2026-12-20, ``RESMAN_DEV`` and four new constants) makes the tank deviation the operator
lets pass depend on workload: 310 units at moderate W, more when busy (task shedding by criterion:
larger drifts are accepted under load) and more when bored (underload). It was chosen among about
60 settings of these constants on the README's 19 and the fresh 19, checked on the 76, and then on
two held-out samples of 38 (ids 800-837 and 900-937, seeds 7 and 8), where the fourth calibration
met 18 and 20 cells and the fifth 21 and 21: 22, 21 and 21 of 22 on the README's 19, the fresh 19
and the 76 (21, 22, 19 before). Resman NL failures, the fourth calibration's one miss (+91 % on the README's 19), are now
+20 %. Tried and not adopted: 36 settings of the shedding and pump-band constants (NL moved
little), and a per-participant RESMAN_DEV (log-normal, sd 0.15-0.35), which raised every
condition's mean without giving NL the paper's many zeros.
Constants (before the first calibration / after it / after the second / now, and why; the
fourth changed one, the fifth one and four new):

==================== ============ ===============================================================
constant             before/after why
==================== ============ ===============================================================
RT_LOAD              0.9 / 2.25   response times stretch more with W (comms 15 s in NL -> 16 s OL);
                                  since the second calibration it drives communications only
SYSMON_RT_LOAD       - / 0.49     new: sysmon presses stretch by 1 + this * max(W - 0.3, 0), apart
                                  from RT_LOAD (the sysmon pattern is mostly time on task, below)
VIGIL_PER_MIN        - / 0.062 / 0.065 new: vigilance decrement. Sysmon noticing (in focus, peripheral,
VIGIL_POWER          - / 1.5      and looks over the gauges) divides by 1 + (0.062 * minutes)^1.5:
                                  0.76 at 7.5 min, 0.28 at 30, 0.18 at 45. Strong, but it is what
                                  the paper's NL row asks for (response 13.2 s vs 17.6, failures
                                  15.2 % vs 14.8 %, with NL slower than OL as in the paper)
VIGIL_RT_PER_MIN     - / 0.036 / 0.045 new: ... and sysmon presses stretch by 1 + this * minutes
VIGIL_FULL_W         - / - / 0.858  third calibration: the decrement's term scales by min(W / 0.858, 1),
                                  so it is about half as large in underload (W about 0.49): vigilance
                                  wanes with the demand it is sustained under (resource theory, Warm,
                                  Parasuraman & Matthews 2008). With the rest of this calibration:
                                  UL sysmon failures 10.0 % -> 4.4 % (paper 5.3)
NOTICE_FOCUS         0.9 / 0.75 / 0.85 / 0.803  failures on the panel in focus (x vigilance)
NOTICE_LIGHT         1.0 / 0.57 / 0.65  light failures outside the focus (x peripheral, load, vigilance)
NOTICE_SCALE         0.55 / 0.22 / 0.16 scale failures (a pointer out of its zone) are subtler still
SYSMON_LOAD          0.35 / 0.5 / 0.8   peripheral noticing of sysmon failures falls with W
SYSMON_RT_S          0.6 / 1.7 / 1.23 / 1.381  noticing to key press (median, before load and time on task)
SCAN_SYSMON          - / 0.08 / 0.77 / 0.832  with nothing urgent, a look over the gauges (x vigilance): a
                                  fresh operator in underload finds failures in 3-4 s
PERIPH_LOAD          0.35 / 0.21  glances at the tanks fall less with W
RESMAN_GLANCE        0.25 / 0.28 / 0.35 glances at the tanks outside the focus
RESMAN_DEV           350 / 310 / 360 / 310  tank deviation at which resman becomes urgent, at moderate W
RESMAN_DEV_LOAD      - / 1000, 0.8   fifth calibration: ... plus 1000 units per unit of W above 0.8
RESMAN_DEV_W0                         (a busy operator accepts larger drifts: OL keeps its failures) ...
RESMAN_DEV_UNDER     - / 400, 0.55   ... and plus 400 per unit of W below 0.55 (a bored one too: UL).
RESMAN_DEV_WU                         NL, at W about 0.8, gets the tightest criterion: 3.0 % -> 1.9 %
                                  (paper 1.6) on the README's 19, UL 5.5 -> 5.0 (6.3), OL 6.0 -> 7.7 (6.9).
                                  A single lower RESMAN_DEV (250-330) took UL and OL down with NL
RESMAN_BAND          200 / 290 / 235    the operator's pump hysteresis around 2500
RESMAN_AWAKE_W       - / 0.45 / 0.32    below this W (underload) glances thin out, tanks drift
                                  (UL 6.8 %, paper 6.3 %)
RESMAN_OUT_OF_LOOP_S - / 32 / 24.265  new: after automation hands resource management back, the
                                  operator leaves the tanks alone for this long (out of the loop): RB
                                  switches resman automation on and off in overload
RESMAN_SHED          - / - / 0.7     third calibration: task shedding. Glances at the tanks fall by up
RESMAN_SHED_W0, _W1  - / - / 0.75, 1.0  to 70 % as W goes from 0.75 to 1.0 (resource management is the
                                  task overloaded operators let go first): OL 4.1 % -> 6.0 % (paper 6.9)
HEAR, HEAR_LOAD      0.98, 0.08 / own prompts missed 6 % of the time, independent of load
                     0.94, 0.0
SLIP, SLIP_LOAD      0.02, 0.08 / 0.07, 0.1 / 0.04, 0.45  wrong frequencies, more often under load
COMM_URGENCY         4.0 / 2.7 / 3.5    urgency of a heard prompt once it can be answered (COMM_HEARD_S)
COMM_READY_S         0 / 0.1 / 0.0      reaction after the frequency is heard (x response-time scale)
COMM_HEARD_S         8 / 8 / 6.0      third calibration: the operator can start answering 6 s into the
                                  8 s prompt, once its frequency has been said (it was the audio's
                                  end): comms NL responses 15.0 s -> 14.0 s (paper 12.3)
TUNE_LOAD            0.3 / 1.0 / 1.1    tuning slows with W
TRACK_GAIN_LOAD      0.6 / 1.25   control gain falls more with W: tracking 22 / 25 / 25 px
TRACK_NOISE(_LOAD)   0.12, 0.2 /  less motor noise at rest, more under load
                     0.045, 0.32
TRACK_URGENT(_PX)    0.6, 5 /     tracking urgency = error / max(target radius, 12 px) - 0.38: the
                     0.38, 12     overload target (15 px) no longer makes tracking the top task
TRACK_URGENT_MAX_PX  inf / 40     fourth calibration: ... and by at most 40 px: operators keep the
                                  cursor near the centre of the wide underload circle (75 px) rather
                                  than letting it drift to 0.68 of its radius: UL 22.2 -> 20.0 px
                                  (paper 18.5) on the README's 19; NL's 45 px circle changes little, OL's not
==================== ============ ===============================================================

``OUT_OF_LOOP_S`` (0 = off) is the same out-of-the-loop delay for every task; it is not used (for
all tasks it made communications fail far more often than the paper's).
``tasks.SystemMonitoring.TIMEOUT_S`` went from OpenMATB's 10 s to 18 s and then 30 s (see there).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["AGENTS", "PAPER_N", "PAPER_RB", "SessionResult", "calibration_table", "run_session", "session_seeds"]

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
                block_s: float | None = None) -> SessionResult:
    """One default session of ``participant`` with ``agent`` (``AGENTS``); the same
    ``session_seed`` gives every agent the same events (common random numbers)."""
    from rlformulate.envs.matb import MATBEnv, SessionMetrics, rule_based_action

    if agent not in AGENTS:
        raise ValueError(f"agent {agent!r}: use one of {', '.join(AGENTS)}")
    env = MATBEnv(participant=participant, **({} if block_s is None else {"block_s": block_s}))
    obs, _ = env.reset(seed=session_seed)
    pick = np.random.default_rng([session_seed, 0xAC7])
    metrics, ret, disc, k, trunc = SessionMetrics(), 0.0, 0.0, 0, False
    while not trunc:
        a = rule_based_action(obs) if agent == "rb" else (0 if agent == "none" else int(pick.integers(5)))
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
            rows.append({"metric": metric, "condition": cond, "sim_mean": mean, "sim_sd": sd, "n": int(len(v)),
                         "paper_mean": p_mean, "paper_sd": p_sd, "rel_error": rel,
                         "pass": bool(abs(rel) <= tolerance),
                         "sim_se": sim_se, "paper_se": paper_se, "z": z, "consistent": bool(abs(z) <= 2.0),
                         "band_se": math.nan if math.isnan(sim_se) else (
                             tolerance * abs(p_mean) / sim_se if sim_se > 0 else math.inf)})
    return rows
