"""MATB-II with a simulated operator, as the gymnasium env ``rlformulate/MATB-v0``.

Modules: ``tasks`` (the four MATB-II tasks), ``schedule`` (conditions, difficulty mapping,
session plan), ``operator`` (traits, attention, latent workload, performance),
``operator_params`` (the operator's constants, ``OperatorParams``), ``physiology``
(1 Hz signals, 30 s windows, workload estimate), ``rewards`` (the paper's r1/r2 terms),
``env`` (``MATBEnv``), ``rule_based`` (the paper's rule-based agent), ``metrics`` (the
paper's per-session task metrics, ``SessionMetrics``) and ``calibration`` (the simulator
against the paper's RB row; the operator's constants are fitted to it, see
docs/matb-calibration.md).

Importing this package registers ``rlformulate/MATB-v0`` (once; importing again is harmless);
``gymnasium.make("rlformulate.envs.matb:rlformulate/MATB-v0")`` imports it on the way.

Simplifications (what a real MATB-II session has that this one does not):

- the operator acts at 1 s resolution (system-monitoring presses at sub-second times); one
  focus at a time, with peripheral noticing and peripheral tracking control standing in for
  split attention; no learning over a session (time on task acts through the vigilance
  decrement, and a slow arousal/fatigue drift and boredom under automation are hidden state:
  ``operator``);
- communications run at 1 s resolution; the radio is selected in one step and tuned at a
  constant rate (a held key); prompts carry no audio content beyond own/other;
- physiology is a linear function of one arousal signal (latent workload less boredom) plus
  AR(1) and sensor noise (no circadian drift, artefacts or missing data), its means
  baseline-corrected against a 30 s rest; speech features are continuous even when the
  operator is silent; ambient noise only reacts to the prompt audio;
- the workload estimate is a calibrated formula, not a trained model;
- the scheduling and pump-status panels are not modelled; pump failures follow our own rate;
- automation follows OpenMATB's solvers (``tasks``: sysmon armed at a failure's onset, keys
  disabled while automated, resman's heuristic, comms at 80 ms per action); the differences
  that remain are listed in each task's docstring.
"""

from __future__ import annotations

import gymnasium

from rlformulate.envs.matb.env import (
    ACTION_MEANINGS,
    DECISION_S,
    FEATURE_GROUPS,
    FEATURES,
    TASK_FEATURES,
    MATBEnv,
)
from rlformulate.envs.matb.metrics import METRICS, SessionMetrics
from rlformulate.envs.matb.operator_params import OperatorParams
from rlformulate.envs.matb.rewards import (
    R1_WEIGHTS,
    R2_WEIGHTS,
    R3_PQ,
    REWARD_COMPONENTS,
    r3_weights,
)
from rlformulate.envs.matb.rule_based import FARTHEST_TASK, rule_based_action
from rlformulate.envs.matb.schedule import CONDITIONS, DEFAULT_SCHEDULE

__all__ = [
    "ACTION_MEANINGS",
    "ACTION_SIZE",
    "CONDITIONS",
    "DECISION_S",
    "DEFAULT_SCHEDULE",
    "ENV_ID",
    "FARTHEST_TASK",
    "FEATURES",
    "FEATURE_GROUPS",
    "METRICS",
    "R1_WEIGHTS",
    "R2_WEIGHTS",
    "R3_PQ",
    "REWARD_COMPONENTS",
    "TASK_FEATURES",
    "MATBEnv",
    "OperatorParams",
    "SessionMetrics",
    "make_env",
    "r3_weights",
    "rule_based_action",
]

ENV_ID = "rlformulate/MATB-v0"
ACTION_SIZE = len(ACTION_MEANINGS)
SESSION_STEPS = 630  # the default 52.5-min session


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="rlformulate.envs.matb.env:MATBEnv")


_register()


def make_env(seed: int | None = None, max_episode_steps: int | None = None, **kwargs) -> gymnasium.Env:
    """Builds ``rlformulate/MATB-v0``.

    Args:
        seed: Seeds the action space only; episodes are seeded through ``reset(seed=...)``.
        max_episode_steps: Optional time limit in env steps (5 s each); the session's own end
            already truncates (630 steps for the default schedule).
        **kwargs: ``MATBEnv`` arguments (``schedule``, ``block_s``, ``participant``, ...).
    """
    env = gymnasium.make(ENV_ID, max_episode_steps=max_episode_steps, **kwargs)
    if seed is not None:
        env.action_space.seed(seed)
    return env
