"""Who meets which agent in which order: the sessions of an online study.

Assignment (the paper: "the selection of RL or RLFT was random"; "the order of these sessions was
randomized"), here balanced as well as random: the second agents (RL, RLFT) are dealt out in equal
shares (the first agent listed gets one more when the count does not divide), and so
are the two orders (RB first, RB second), each by its own permutation of the participants drawn
from the study seed. Both sessions of a participant run the same scenario (the same event seed),
as two runs of one scripted MATB-II session would.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class ParticipantSession:
    """One session of one participant with one agent: plain data, safe to pass between tasks."""

    name: str  # "p1003-RB": the session's candidate name and MLflow child run
    participant: int
    agent: str  # RB, RL or RLFT
    order: int  # 1 = the participant's first session, 2 = the second
    scenario_seed: int  # the env's reset seed (the same for both sessions of a participant)

    def to_dict(self) -> dict:
        return asdict(self)


def assign_agents(n: int, second: list[str], seed: int) -> tuple[list[str], list[bool]]:
    """(second agent of each participant, whether RB comes first), balanced and shuffled with ``seed``."""
    rng = np.random.default_rng([int(seed), 0x0E7A1])
    deal = [second[i % len(second)] for i in range(n)]
    agents = [deal[i] for i in rng.permutation(n)]
    orders = [bool(i % 2 == 0) for i in range(n)]
    rb_first = [orders[i] for i in rng.permutation(n)]
    return agents, rb_first


def participant_sessions(n: int, first_id: int, second: list[str], seed: int) -> list[ParticipantSession]:
    """Every session of ``n`` participants (ids from ``first_id``), each participant's in the order they do them."""
    agents, rb_first = assign_agents(n, second, seed)
    scenario = np.random.default_rng([int(seed), 0x5CE7]).integers(2**31, size=n)
    out = []
    for i in range(n):
        pid = first_id + i
        pair = ["RB", agents[i]] if rb_first[i] else [agents[i], "RB"]
        out += [ParticipantSession(f"p{pid}-{a}", pid, a, k + 1, int(scenario[i])) for k, a in enumerate(pair)]
    return out
