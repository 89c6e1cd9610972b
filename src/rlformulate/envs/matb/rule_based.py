"""The paper's rule-based (RB) automation agent, the behaviour policy of the MATB datasets.

"It monitors the human's estimated workload and activates automatically when the human is
overloaded. During overload conditions, the agent automates the task that is farthest from the
one the human is currently engaged with." (shared/paper, Online Evaluation.)

*Overloaded*: the estimated overall workload (``wl_overall``) is at least ``threshold`` (33, the
lower end of the study's overload range 33-39); once automating, the agent keeps automating
until the estimate falls below ``threshold - release`` (hysteresis, so it does not flicker).

*Farthest* on the MATB-II screen (OpenMATB placements): system monitoring top-left, tracking
top-centre, communications bottom-left, resource management bottom-centre. On this 2 x 2 grid
the farthest task is the diagonal one: sysmon <-> resman, tracking <-> comm. The engaged task
is the one with the largest ``engaged_*`` share in the last step; if the operator engaged with
none, the current automation is kept, or tracking (the continuous task) is automated.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rlformulate.envs.matb.env import FEATURES
from rlformulate.envs.matb.operator import TASKS

__all__ = ["FARTHEST_TASK", "rule_based_action"]

#: Engaged task -> the task farthest from it on the MATB-II screen.
FARTHEST_TASK: dict[str, str] = {"sysmon": "resman", "resman": "sysmon", "tracking": "comm", "comm": "tracking"}


def rule_based_action(
    source, threshold: float = 33.0, release: float = 3.0, feature_names: Sequence[str] = FEATURES
) -> int:
    """The RB agent's action (0 none, 1 + task index) for an observation or an env.

    Args:
        source: An observation with ``feature_names`` (shape ``(len(feature_names),)``), or a
            (wrapped) ``MATBEnv`` whose last observation is used.
        threshold: Estimated overall workload from which the operator counts as overloaded.
        release: Hysteresis: an active automation stays on down to ``threshold - release``.
        feature_names: Names of ``source``'s entries; must include ``wl_overall``, the four
            ``engaged_*`` and the four ``auto_*`` features.
    """
    if hasattr(source, "unwrapped"):
        env = source.unwrapped
        if env.last_obs is None:
            raise RuntimeError("rule_based_action(env): reset the env first")
        obs, feature_names = env.last_obs, env.feature_names
    else:
        obs = np.asarray(source, dtype=np.float64).reshape(-1)
    names = list(feature_names)
    if len(obs) != len(names):
        raise ValueError(f"rule_based_action: observation has {len(obs)} values but {len(names)} feature names")
    try:
        wl = float(obs[names.index("wl_overall")])
        engaged = [float(obs[names.index(f"engaged_{k}")]) for k in TASKS]
        auto = [float(obs[names.index(f"auto_{k}")]) for k in TASKS]
    except ValueError as e:
        raise ValueError(f"rule_based_action needs wl_overall, engaged_* and auto_* features: {e}") from None
    current = int(np.argmax(auto)) if max(auto) > 0.5 else -1
    limit = threshold - release if current >= 0 else threshold
    if wl < limit:
        return 0
    if max(engaged) <= 0.0:
        return 1 + (current if current >= 0 else TASKS.index("tracking"))
    farthest = FARTHEST_TASK[TASKS[int(np.argmax(engaged))]]
    return 1 + TASKS.index(farthest)
