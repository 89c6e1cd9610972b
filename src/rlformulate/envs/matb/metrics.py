"""The paper's per-session MATB-II task metrics (table "Individual task performance in NASA MATB-II").

``SessionMetrics`` accumulates one session, decision by decision, from the simulator's per-step
``info`` and the action taken, and gives the metrics per workload condition (``UL``, ``NL``,
``OL``) and ``overall`` (the whole session, pooled). A decision belongs to the condition of the
block it starts in (``info["condition"]``); an event (a system-monitoring failure, an own prompt)
belongs to the condition of the decision its onset falls in, however late it is resolved: a prompt
of the last seconds of an OL block that times out in the next UL block is an OL failure (UL has
no prompts).

The paper names the metrics but does not define them; these are our definitions:

=========================== ====== ===================================================================
metric                      unit   definition (over the decisions of the condition)
=========================== ====== ===================================================================
tracking_rmse_px            px     root mean square cursor-centre distance: ``sqrt(mean_steps rmse^2)``
                                   of the per-step RMS error (every step lasts 5 s, so time-weighted)
sysmon_response_s           s      mean time from failure onset to the operator's key press, over the
                                   failures the operator fixed (automation's fixed 1 s latency is not a
                                   response time; its fixes count in the failure rate)
sysmon_failure_pct          %      failures that timed out unfixed (misses), per 100 resolved failures
                                   (fixed by operator or automation, or missed); false alarms excluded
resman_failure_pct          %      share of time a target tank (A or B) is outside 2000-3000, averaged
                                   over the two tanks (tank-seconds out of range / (2 x seconds))
comms_response_s            s      mean time from an own-callsign prompt's onset to the operator's
                                   correct confirmation (automated answers excluded, as for sysmon)
comms_failure_pct           %      own-callsign prompts not answered correctly (timed out, or a wrong
                                   radio/frequency confirmed), per 100 resolved own prompts; answers to
                                   another callsign's prompt are not counted
automation_freq_<task>      share  share of decisions that automate <task> (tracking, sysmon, resman,
                                   comms); the rest automate another task or none
action_change_rate          share  share of decisions whose action differs from the previous decision's
                                   (the session's first decision has none and is not counted)
=========================== ====== ===================================================================

Response times are the operator's (the usual MATB-II measure); failure rates are the team's
(an event automation handled did not fail). A cell with nothing to measure is NaN: comms in
``UL`` (no prompts there), a response time with no operator response, the change rate of a condition whose only decision is the session's first.
Response times are pooled over events, so ``overall`` weights conditions by their events (as the
paper's ``Overall`` column, which sits near its ``Overload`` one, suggests).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import defaultdict
from typing import Any

__all__ = ["CONDITION_ORDER", "METRICS", "SessionMetrics"]

#: Metric name -> unit and meaning, in the paper's table order (then the figures').
METRICS: dict[str, str] = {
    "tracking_rmse_px": "px: RMS cursor-centre distance",
    "sysmon_response_s": "s: mean failure onset to the operator's fix",
    "sysmon_failure_pct": "%: failures missed (timed out) per 100 resolved",
    "resman_failure_pct": "%: share of time a target tank is outside 2000-3000 (mean of A and B)",
    "comms_response_s": "s: mean own-prompt onset to the operator's correct confirmation",
    "comms_failure_pct": "%: own prompts timed out or answered wrongly, per 100 resolved",
    "automation_freq_tracking": "share of decisions automating tracking",
    "automation_freq_sysmon": "share of decisions automating system monitoring",
    "automation_freq_resman": "share of decisions automating resource management",
    "automation_freq_comms": "share of decisions automating communications",
    "action_change_rate": "share of decisions whose action differs from the previous one",
}
#: Rows come out in this condition order.
CONDITION_ORDER: tuple[str, ...] = ("UL", "NL", "OL", "overall")

_AUTOMATES = {"sysmon": 1, "tracking": 2, "resman": 3, "comms": 4}  # env action of each task
_TANKS = 2  # target tanks A and B


class _Tally:
    """Sums of one condition (or the whole session)."""

    def __init__(self) -> None:
        self.steps = 0
        self.step_s = 0.0
        self.err2 = 0.0
        self.sys_rts: list[float] = []
        self.sys_resolved = self.sys_missed = 0
        self.tank_s_out = 0.0
        self.com_rts: list[float] = []
        self.com_resolved = self.com_failed = 0
        self.actions: dict[int, int] = defaultdict(int)
        self.changes = self.change_base = 0

    def values(self) -> dict[str, float]:
        nan = math.nan
        v = {
            "tracking_rmse_px": math.sqrt(self.err2 / self.steps) if self.steps else nan,
            "sysmon_response_s": sum(self.sys_rts) / len(self.sys_rts) if self.sys_rts else nan,
            "sysmon_failure_pct": 100.0 * self.sys_missed / self.sys_resolved if self.sys_resolved else nan,
            "resman_failure_pct": 100.0 * self.tank_s_out / (_TANKS * self.step_s) if self.step_s else nan,
            "comms_response_s": sum(self.com_rts) / len(self.com_rts) if self.com_rts else nan,
            "comms_failure_pct": 100.0 * self.com_failed / self.com_resolved if self.com_resolved else nan,
        }
        for task, a in _AUTOMATES.items():
            v[f"automation_freq_{task}"] = self.actions[a] / self.steps if self.steps else nan
        v["action_change_rate"] = self.changes / self.change_base if self.change_base else nan
        return {m: float(v[m]) for m in METRICS}


class SessionMetrics:
    """The paper's task metrics of one session, per condition and overall.

    Call ``add(info, action)`` once per ``env.step``, with the step's ``info`` and the action
    taken (0 none, 1 sysmon, 2 tracking, 3 resman, 4 comms); ``rows()`` gives the long table.
    """

    def __init__(self, step_s: float = 5.0) -> None:
        self.step_s = float(step_s)  # simulated seconds per decision (the env's DECISION_S)
        self._by: dict[str, _Tally] = defaultdict(_Tally)
        self._prev: int | None = None
        self._starts: list[float] = []  # start time (s) of each decision so far ...
        self._conds: list[str] = []  # ... and its condition

    def _condition_at(self, t: float) -> str:
        """The condition of the decision that time ``t`` falls in (the first one's for earlier times)."""
        return self._conds[max(bisect_right(self._starts, t + 1e-9) - 1, 0)]

    def add(self, info: dict[str, Any], action: int) -> None:
        """Adds one decision: the ``info`` of the ``env.step(action)`` that made it."""
        try:
            cond = str(info["condition"])
            start = float(info["t_s"]) - self.step_s
            perf = info["performance"]
            err = float(perf["track_rmse_px"])
            tank_s_out = float(perf["resman_tank_s_out"])
            sysmon, comms = list(perf["sysmon_resolved"]), list(perf["comm_resolved"])
        except KeyError as e:
            raise KeyError(f"SessionMetrics.add: info lacks {e.args[0]!r} (pass the info of rlformulate/MATB-v0's "
                           "step; 'performance' holds the task counters)") from None
        if self._starts and start < self._starts[-1]:
            raise ValueError(f"SessionMetrics.add: decisions out of order (t_s {start + self.step_s} after "
                             f"{self._starts[-1] + self.step_s}); use one SessionMetrics per session")
        self._starts.append(start)
        self._conds.append(cond)
        action = int(action)
        for tally in (self._by[cond], self._by["overall"]):
            tally.steps += 1
            tally.step_s += self.step_s
            tally.err2 += err * err
            tally.tank_s_out += tank_s_out
            tally.actions[action] += 1
            if self._prev is not None:
                tally.change_base += 1
                tally.changes += action != self._prev
        self._prev = action
        for onset, outcome, latency in sysmon:
            for tally in (self._by[self._condition_at(onset)], self._by["overall"]):
                tally.sys_resolved += 1
                tally.sys_missed += outcome == "miss"
                if outcome == "hit":
                    tally.sys_rts.append(float(latency))
        for onset, outcome, latency in comms:
            for tally in (self._by[self._condition_at(onset)], self._by["overall"]):
                tally.com_resolved += 1
                tally.com_failed += outcome in ("error", "timeout")
                if outcome == "hit":
                    tally.com_rts.append(float(latency))

    def values(self, condition: str) -> dict[str, float]:
        """Metric -> value for ``condition`` (``UL``, ``NL``, ``OL`` or ``overall``); NaN if unseen."""
        return (self._by[condition] if condition in self._by else _Tally()).values()

    def rows(self) -> list[dict[str, Any]]:
        """Long format: ``{"condition", "metric", "value"}`` for every condition and metric."""
        extra = sorted(c for c in self._by if c not in CONDITION_ORDER)
        return [{"condition": c, "metric": m, "value": v}
                for c in (*CONDITION_ORDER[:-1], *extra, "overall") for m, v in self.values(c).items()]
