"""``kind: state_space``: pick the state representation (the paper's "State space selection via DM-FQE").

- ``config``: the study's pydantic model, ``StudyConfig``;
- ``plan``: candidate spaces, their union and the reward against the data; keys; validation;
- ``evaluate``: one candidate in two halves (CQL on its space; FQE on the union and ground-truth rollouts);
- ``results``: ranking, selection and its record; ``report``: the printed table.
"""

from rlformulate.studies.registry import StudyKind, lazy_exports, register
from rlformulate.studies.state_space.config import StudyConfig
from rlformulate.studies.state_space.plan import StudyPlan, plan_study, training_key, validate_study
from rlformulate.studies.state_space.report import render_state_space

KIND = register(StudyKind(
    name="state_space",
    config=StudyConfig,
    validate=validate_study,
    flow="rlformulate.flows.state_space:run_state_space_study",
    render=render_state_space,
))

__all__ = ["KIND", "StudyConfig", "StudyPlan", "assess_candidate", "assess_in_child_run", "build_result", "is_baseline",
           "plan_study", "record_selection", "render_state_space", "score_candidate", "train_candidate",
           "train_in_child_run", "training_key", "validate_study"]

# The rest loads on first use (``evaluate`` imports d3rlpy and torch): reading a config needs neither.
__getattr__ = lazy_exports(__name__, {
    "assess_candidate": "evaluate",
    "assess_in_child_run": "evaluate",
    "is_baseline": "evaluate",
    "score_candidate": "evaluate",
    "train_candidate": "evaluate",
    "train_in_child_run": "evaluate",
    "build_result": "results",
    "record_selection": "results",
})
