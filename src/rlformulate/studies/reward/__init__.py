"""``kind: reward``: pick the reward function (the paper's "Reward function selection via DM-FQE").

- ``config``: the study's pydantic model, ``RewardStudyConfig``;
- ``plan``: state space and candidate rewards against the data; keys; validation;
- ``policies``: the good and bad policies (pi+ and pi-), resolved or trained once;
- ``evaluate``: one reward candidate (relabel, FQE for pi+ and pi-, their ``separation``);
- ``results``: ranking by separation and its record; ``report``: the printed table and plot.
"""

from rlformulate.studies.registry import StudyKind, lazy_exports, register
from rlformulate.studies.reward.config import RewardStudyConfig
from rlformulate.studies.reward.plan import (
    RewardPlan,
    plan_reward_study,
    validate_reward_study,
)
from rlformulate.studies.reward.report import render_reward

KIND = register(StudyKind(
    name="reward",
    config=RewardStudyConfig,
    validate=validate_reward_study,
    flow="rlformulate.flows.reward:run_reward_study",
    render=render_reward,
))

__all__ = ["KIND", "RewardPlan", "RewardStudyConfig", "build_reward_result", "evaluate_reward", "plan_reward_study",
           "policy_values", "prepare_policies", "record_reward_selection", "render_reward", "score_reward",
           "validate_reward_study"]

# The rest loads on first use (``evaluate`` imports d3rlpy and torch): reading a config needs neither.
__getattr__ = lazy_exports(__name__, {
    "evaluate_reward": "evaluate",
    "score_reward": "evaluate",
    "policy_values": "policy_pair",
    "prepare_policies": "policy_pair",
    "build_reward_result": "results",
    "record_reward_selection": "results",
})
