"""Workload conditions, OpenMATB's difficulty mapping, and the session schedule.

A workload condition is one difficulty ``d`` in [0, 1], mapped to event rates the way OpenMATB's
scenario generator does it (``scenario_generator.py``; shared/FACTS.md "Difficulty d"):

- tracking target proportion = ``1 - d`` (target radius as a share of the reticle half-width);
- leak of tanks A and B = ``1200 * d`` units/min (1200 = half the flow of pumps 2, 4, 5 and 6);
- system-monitoring failures: ``int(d * block / 11 s)`` light failures *and* as many scale
  failures per block (11 s = the 10 s alert timeout + 1 s refractory), non-overlapping;
- communications prompts: ``int(d * block / 14 s)`` per block (14 s = OpenMATB's average
  prompt duration of 13 s + 1 s refractory), half of them for the own callsign.

The ``d`` values are OpenMATB's generator levels (``DIFFICULTY_MIN = 0.25``,
``DIFFICULTY_MAX = 0.85``, three steps): underload ``UL`` 0.25, normal ``NL`` 0.55, overload
``OL`` 0.85. Per the paper there are **no communications prompts in underload**.
Pump failures are not in OpenMATB's generator; ours: ``int(d * block / 75 s)`` failures of one
of the supply pumps 1-6 per block, each lasting 15 s.

Per 7.5-min block this gives:

==== ==== ============ ============== =========== ============ =============
cond  d   target prop. leak (u/min)   sysmon fail comm prompts pump failures
==== ==== ============ ============== =========== ============ =============
UL   0.25 0.75          300           10 + 10      0            1
NL   0.55 0.45          660           22 + 22     17            3
OL   0.85 0.15         1020           34 + 34     27            5
==== ==== ============ ============== =========== ============ =============

The default session is the study's: OL-UL-OL-NL-UL-NL-OL in 7.5-min blocks (52.5 min).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "CONDITIONS",
    "DEFAULT_BLOCK_S",
    "DEFAULT_SCHEDULE",
    "Block",
    "Condition",
    "SessionPlan",
    "parse_schedule",
    "plan_session",
]

SYSMON_SLOT_S = 11.0  # alert timeout 10 s + refractory 1 s
COMM_SLOT_S = 14.0  # OpenMATB's average prompt duration 13 s + refractory 1 s
PUMP_FAILURE_SLOT_S = 75.0
PUMP_FAILURE_DURATION_S = 15.0
MAX_LEAK_PER_MIN = 1200.0  # (600 + 600 + 600 + 600) / 2, pumps 2, 4, 5, 6


@dataclass(frozen=True)
class Condition:
    """One workload condition: a difficulty ``d`` and whether audio prompts occur."""

    name: str
    difficulty: float
    comm_prompts: bool = True

    @property
    def target_proportion(self) -> float:
        return 1.0 - self.difficulty

    @property
    def leak_per_min(self) -> float:
        return MAX_LEAK_PER_MIN * self.difficulty

    def n_sysmon_failures(self, block_s: float) -> int:
        """Light failures per block (as many scale failures again)."""
        return min(int(self.difficulty * block_s / SYSMON_SLOT_S), int(block_s / SYSMON_SLOT_S))

    def n_comm_prompts(self, block_s: float) -> int:
        if not self.comm_prompts:
            return 0
        return min(int(self.difficulty * block_s / COMM_SLOT_S), int(block_s / COMM_SLOT_S))

    def n_pump_failures(self, block_s: float) -> int:
        return int(self.difficulty * block_s / PUMP_FAILURE_SLOT_S)


#: The three conditions, keyed by the paper's abbreviations.
CONDITIONS: dict[str, Condition] = {
    "UL": Condition("UL", 0.25, comm_prompts=False),
    "NL": Condition("NL", 0.55),
    "OL": Condition("OL", 0.85),
}
_ALIASES = {"underload": "UL", "normal": "NL", "normalload": "NL", "overload": "OL"}

DEFAULT_BLOCK_S = 450.0  # 7.5 min
DEFAULT_SCHEDULE: tuple[str, ...] = ("OL", "UL", "OL", "NL", "UL", "NL", "OL")


@dataclass(frozen=True)
class Block:
    condition: Condition
    start_s: float
    duration_s: float

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


def _condition(name: Any, where: str) -> Condition:
    key = str(name).strip()
    key = _ALIASES.get(key.lower().replace(" ", "").replace("_", ""), key.upper())
    if key not in CONDITIONS:
        raise ValueError(
            f"{where}: unknown workload condition {name!r}; use one of UL, NL, OL "
            "(or underload, normal, overload)"
        )
    return CONDITIONS[key]


def parse_schedule(
    schedule: Iterable[Any] | None = None, block_s: float = DEFAULT_BLOCK_S
) -> list[Block]:
    """Blocks of a session.

    Args:
        schedule: Items of ``"OL"`` (lasting ``block_s``), ``("OL", 300)`` or
            ``{"condition": "OL", "duration_s": 300}``. ``None`` = the study's default.
        block_s: Duration of items that give none (seconds, a multiple of 5).
    """
    items = list(DEFAULT_SCHEDULE if schedule is None else schedule)
    if not items:
        raise ValueError("schedule: empty; give at least one block, e.g. ['OL']")
    blocks, start = [], 0.0
    for i, item in enumerate(items):
        where = f"schedule[{i}]"
        if isinstance(item, dict):
            if "condition" not in item:
                raise ValueError(f"{where}: a block dict needs 'condition' (and optionally 'duration_s')")
            cond, dur = _condition(item["condition"], where), float(item.get("duration_s", block_s))
        elif isinstance(item, (tuple, list)):
            if len(item) != 2:
                raise ValueError(f"{where}: a block tuple is (condition, duration_s); got {item!r}")
            cond, dur = _condition(item[0], where), float(item[1])
        else:
            cond, dur = _condition(item, where), float(block_s)
        if dur <= 0 or abs(dur / 5.0 - round(dur / 5.0)) > 1e-9:
            raise ValueError(f"{where}: duration_s must be a positive multiple of 5 s; got {dur}")
        blocks.append(Block(cond, start, dur))
        start += dur
    return blocks


@dataclass
class SessionPlan:
    """Every scheduled event of a session, in simulated seconds from its start.

    ``sysmon``: ``(t, gauge)`` with gauges 0-3 the scales F1-F4 and 4-5 the lights F5-F6.
    ``comm``: ``(t, own_callsign, radio, offset_tenths)``; the sign of the offset is chosen at
    the prompt so the target stays in 108.0-137.0 MHz.
    ``pumps``: ``(t, pump_index 0-7, duration_s)``.
    """

    blocks: list[Block]
    sysmon: list[tuple[float, int]] = field(default_factory=list)
    comm: list[tuple[float, bool, int, int]] = field(default_factory=list)
    pumps: list[tuple[float, int, float]] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return self.blocks[-1].end_s

    def block_at(self, t: float) -> Block:
        for b in self.blocks:
            if t < b.end_s:
                return b
        return self.blocks[-1]


def _onsets(rng: np.random.Generator, n: int, slot_s: float, start: float, span: float) -> list[float]:
    """``n`` non-overlapping slots of ``slot_s`` placed at random in ``[start, start+span)``,
    onsets on the 200 ms system-monitoring grid."""
    free = span - n * slot_s
    if n <= 0 or free < 0:
        return []
    gaps = np.sort(rng.uniform(0.0, free, size=n))
    return [round((start + g + i * slot_s) * 5.0) / 5.0 for i, g in enumerate(gaps)]


def _cycled(rng: np.random.Generator, items: list[int], k: int) -> list[int]:
    """OpenMATB's ``choices``: shuffled passes over ``items`` so each recurs equally often."""
    out: list[int] = []
    while len(out) < k:
        out.extend(rng.permutation(items).tolist())
    return [int(v) for v in out[:k]]


def plan_session(blocks: list[Block], rng: np.random.Generator) -> SessionPlan:
    """Draws the events of every block (see the module docstring for the rates)."""
    plan = SessionPlan(blocks)
    for b in blocks:
        c, n = b.condition, b.condition.n_sysmon_failures(b.duration_s)
        lights = _onsets(rng, n, SYSMON_SLOT_S, b.start_s, b.duration_s)
        scales = _onsets(rng, n, SYSMON_SLOT_S, b.start_s, b.duration_s)
        plan.sysmon += list(zip(lights, _cycled(rng, [4, 5], len(lights))))
        plan.sysmon += list(zip(scales, _cycled(rng, [0, 1, 2, 3], len(scales))))
        prompts = _onsets(rng, c.n_comm_prompts(b.duration_s), COMM_SLOT_S, b.start_s, b.duration_s)
        own = _cycled(rng, [1, 0], len(prompts))
        for t, o in zip(prompts, own):
            plan.comm.append((t, bool(o), int(rng.integers(4)), int(rng.integers(50, 61))))
        fails = _onsets(rng, c.n_pump_failures(b.duration_s), PUMP_FAILURE_SLOT_S, b.start_s, b.duration_s)
        plan.pumps += [(t, int(rng.integers(6)), PUMP_FAILURE_DURATION_S) for t in fails]
    plan.sysmon.sort()
    plan.comm.sort()
    plan.pumps.sort()
    return plan
