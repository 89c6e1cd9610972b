"""``kind: ope_quality``: how good is each estimator (the paper's "Off-Policy Evaluation performance" table, redone).

- ``config``: the study's pydantic model, ``OPEQualityStudyConfig``;
- ``plan``: state space, reward and behaviour source against the data; keys; validation;
- ``behavior``: the behaviour policy's probabilities, once per study;
- ``evaluate``: one policy (resolve or train it, FQE, every estimator, ground-truth rollouts);
- ``results``: each estimator's quality against the ground truth and the record; ``report``: the tables.
"""

from rlformulate.studies.ope_quality.config import OPEQualityStudyConfig
from rlformulate.studies.ope_quality.plan import (
    QualityPlan,
    plan_quality_study,
    validate_ope_quality,
)
from rlformulate.studies.ope_quality.report import render_ope_quality
from rlformulate.studies.registry import StudyKind, lazy_exports, register

KIND = register(StudyKind(
    name="ope_quality",
    config=OPEQualityStudyConfig,
    validate=validate_ope_quality,
    flow="rlformulate.flows.ope_quality:run_ope_quality_study",
    render=render_ope_quality,
))

__all__ = ["KIND", "OPEQualityStudyConfig", "QualityPlan", "build_quality_result", "evaluate_policy",
           "plan_quality_study", "prepare_behavior", "record_quality", "render_ope_quality", "score_policy",
           "validate_ope_quality"]

# The rest loads on first use (``evaluate`` imports d3rlpy and torch): reading a config needs neither.
__getattr__ = lazy_exports(__name__, {
    "prepare_behavior": "behavior",
    "evaluate_policy": "evaluate",
    "score_policy": "evaluate",
    "build_quality_result": "results",
    "record_quality": "results",
})
