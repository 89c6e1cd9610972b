"""``kind: online_eval``: the paper's MATB-II online study (RB vs RL vs RLFT with simulated participants).

- ``config``: the study's pydantic model, ``OnlineEvalConfig``;
- ``sessions``: participants and the balanced random assignment and order of their sessions;
- ``plan``: the block schedule, session keys, validation, the parent run;
- ``evaluate``: one participant session in the simulator (RB, RL, or RLFT fine-tuned after every block);
- ``analysis``: mean (sd) by agent x condition, Mann-Whitney U tests and bar plots of any long-format table;
- ``results``: the long-format table, its analysis and the record; ``report``: the printed tables.
"""

from rlformulate.studies.online_eval.analysis import (
    Analysis,
    analyze,
    mann_whitney,
    read_table,
    summarize,
)
from rlformulate.studies.online_eval.config import OnlineEvalConfig
from rlformulate.studies.online_eval.evaluate import evaluate_session, run_session
from rlformulate.studies.online_eval.plan import (
    block_schedule,
    plan_sessions,
    validate_online_eval,
)
from rlformulate.studies.online_eval.report import render_online_eval
from rlformulate.studies.online_eval.results import (
    build_online_result,
    record_online_result,
)
from rlformulate.studies.online_eval.sessions import ParticipantSession, assign_agents
from rlformulate.studies.registry import StudyKind, register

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
