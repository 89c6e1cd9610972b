"""The paper's MATB-II reward terms, as named components and weights.

The paper's table (shared/paper, "Reward function candidates for the NASA-MATB-II task
environment") lists the terms of r1 (penalise bad behaviour, weights a-g) and r2 (reward good
behaviour, weights h-m); ``r3 = p * r1 + q * r2``. Each term below is one component of
``info["reward_components"]``, logged **unweighted and with its sign**. A component is the sum,
over the five simulated seconds of an env step, of the term evaluated once per second (the
study's 1 s timestep), except ``sysmon_fixes``, which counts events.

r1 (each <= 0)

=================== ==== ==================================================== ===============
component           wt   per-second term                                       unit (per step)
=================== ==== ==================================================== ===============
sysmon_gauges_out   a    -(# scales outside the normal zone 3-7)               gauge * s
sysmon_lights_out   b    -(# lights not in their default state)                light * s
track_error         c    -(RMS cursor-centre distance over the second)         px * s
resman_out_of_range d    -(units A is outside 2000-3000 + units B is outside)  unit * s
comm_timeout        e    -max(t_since_prompt - 8, 0) * (1 - (radio_ok +       s * s
                         freq_ok)/2), see below
human_idle          f    -1 if the operator made no input in the second        s
automation_on       g    -1 if a task is automated                             s
=================== ==== ==================================================== ===============

r2 (each >= 0)

=================== ==== ==================================================== ===============
component           wt   term                                                  unit (per step)
=================== ==== ==================================================== ===============
sysmon_fixes        h    +1 per gauge or light failure fixed (by the operator  fix
                         or by automation) in the step
track_bonus         i    +max(max_err/2 - tracking error, 0), max_err = the    px * s
                         reticle's half-diagonal (the largest possible error)
resman_in_range     j    +1 per target tank (A, B) inside 2000-3000            tank * s
comm_ok             k    +(radio_ok + freq_ok)/2                               s
human_active        l    +1 if the operator made some input in the second      s
no_automation       m    +1 if no task is automated                            s
=================== ==== ==================================================== ===============

``comm_timeout`` is non-zero only while an own-callsign prompt is pending and more than 8 s
old, scaled by how much of the answer is still *missing* (``radio_ok``: the prompt's radio is
selected; ``freq_ok``: that radio is on the target frequency). The paper's table writes the
factor as ``(radio_ok + freq_ok)/2``; read literally, an ignored prompt (both flags 0) costs
nothing and an almost-finished late answer costs the most, the opposite of a timeout penalty,
so we take it for a slip and use ``1 - (radio_ok + freq_ok)/2`` (issue 33; the k term of r2
keeps the paper's ``(radio_ok + freq_ok)/2``). With no prompt pending both flags are 1 and
the term is 0. ``comm_timeout_term`` is the per-second value.

The weights are ours (the paper gives only letters). Since issue 33 they are chosen as a
designer would, so that no task's automation dominates the return: automating a task for a
whole session changes that task's own terms by a similar amount for every task (on the README's
19 participants, always automating sysmon, tracking, resman or comms gains 860, 1210, 1730 and
910 over no automation in that task's terms), and an automated second costs ``g + m = 0.6``
against a manual one, about what automating one task in overload saves, so automation pays
only where the operator needs it. (Before, a gauge-second out of range weighed 1.0 and a fix
2.0 while a second of automation cost 0.4, and automating sysmon was worth 2.7 per automated
second, tracking 1.4, resman 1.2 and comms 0.8: always automating sysmon was the best policy.)
"""

from __future__ import annotations

__all__ = [
    "R1_WEIGHTS", "R2_WEIGHTS", "R3_PQ", "REWARD_COMPONENTS", "comm_timeout_term", "r3_weights", "weighted_sum",
]

#: r1 component -> weight (the paper's a-g).
R1_WEIGHTS: dict[str, float] = {
    "sysmon_gauges_out": 0.15,  # a, per gauge*s
    "sysmon_lights_out": 0.15,  # b, per light*s
    "track_error": 0.007,  # c, per px*s
    "resman_out_of_range": 0.0015,  # d, per unit*s
    "comm_timeout": 1.0,  # e, per s*s
    "human_idle": 0.2,  # f
    "automation_on": 0.1,  # g: what an automated second costs ...
}
#: r2 component -> weight (the paper's h-m).
R2_WEIGHTS: dict[str, float] = {
    "sysmon_fixes": 0.5,  # h
    "track_bonus": 0.007,  # i
    "resman_in_range": 0.4,  # j
    "comm_ok": 0.5,  # k
    "human_active": 0.1,  # l
    "no_automation": 0.5,  # m: ... and what a manual second earns (together 0.6 per automated second)
}
#: Default (p, q) of r3 = p * r1 + q * r2; the env's own reward uses them.
R3_PQ: tuple[float, float] = (1.0, 1.0)

#: Names written into ``info["reward_components"]``, r1's then r2's.
REWARD_COMPONENTS: tuple[str, ...] = tuple(R1_WEIGHTS) + tuple(R2_WEIGHTS)


def r3_weights(p: float = R3_PQ[0], q: float = R3_PQ[1]) -> dict[str, float]:
    """Component weights of r3 = p * r1 + q * r2."""
    return {**{c: p * w for c, w in R1_WEIGHTS.items()}, **{c: q * w for c, w in R2_WEIGHTS.items()}}


def weighted_sum(components: dict[str, float], weights: dict[str, float]) -> float:
    """``sum_c weights[c] * components[c]``."""
    return float(sum(w * components[c] for c, w in weights.items()))


def comm_timeout_term(elapsed_s: float | None, radio_ok: float, freq_ok: float) -> float:
    """The per-second ``comm_timeout`` value (<= 0): ``-max(elapsed - 8, 0) * (1 - (radio_ok +
    freq_ok) / 2)`` while an own prompt is pending (``elapsed_s`` = its age, None when none is)."""
    if elapsed_s is None:
        return 0.0
    return -max(elapsed_s - 8.0, 0.0) * (1.0 - (radio_ok + freq_ok) / 2.0)
