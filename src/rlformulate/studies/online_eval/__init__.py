"""``kind: online_eval``: the paper's MATB-II online study (RB vs RL vs RLFT with simulated participants).

- ``config``: the study's pydantic model, ``OnlineEvalConfig``;
- ``sessions``: participants and the balanced random assignment and order of their sessions;
- ``plan``: the block schedule, session keys, validation, the parent run;
- ``evaluate``: one participant session in the simulator (RB, RL, or RLFT fine-tuned after every block);
- ``analysis``: mean (sd) by agent x condition, Mann-Whitney U tests and bar plots of any long-format table;
- ``results``: the long-format table, its analysis and the record; ``report``: the printed tables.
"""

from rlformulate.studies.online_eval.config import OnlineEvalConfig
from rlformulate.studies.online_eval.plan import (
    block_schedule,
    plan_sessions,
    validate_online_eval,
)
from rlformulate.studies.online_eval.report import render_online_eval
from rlformulate.studies.registry import StudyKind, lazy_exports, register

KIND = register(StudyKind(
    name="online_eval",
    config=OnlineEvalConfig,
    validate=validate_online_eval,
    flow="rlformulate.flows.online_eval:run_online_eval_study",
    render=render_online_eval,
))

__all__ = ["KIND", "Analysis", "OnlineEvalConfig", "ParticipantSession", "analyze", "assign_agents", "block_schedule",
           "build_online_result", "evaluate_session", "mann_whitney", "plan_sessions", "read_table",
           "record_online_result", "render_online_eval", "run_session", "summarize", "validate_online_eval"]

# The rest loads on first use (``evaluate`` imports d3rlpy and torch): reading a config needs neither.
__getattr__ = lazy_exports(__name__, {
    "Analysis": "analysis",
    "analyze": "analysis",
    "mann_whitney": "analysis",
    "read_table": "analysis",
    "summarize": "analysis",
    "evaluate_session": "evaluate",
    "run_session": "evaluate",
    "build_online_result": "results",
    "record_online_result": "results",
    "ParticipantSession": "sessions",
    "assign_agents": "sessions",
})
