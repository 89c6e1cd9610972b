"""The online study's plan: the sessions (``sessions``), the blocks of a session, keys, validation."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from rlformulate import tracking
from rlformulate.config.load import ConfigError
from rlformulate.data.schemas import dataset_schema
from rlformulate.data.table import LoggedDataset
from rlformulate.fingerprint import cache_version
from rlformulate.formulation.rewards import build_reward
from rlformulate.policies.references import PolicyHandle, resolve_reference
from rlformulate.runs.execution import FlowRun, StudySession, open_session
from rlformulate.studies.online_eval.config import OnlineEvalConfig
from rlformulate.studies.online_eval.sessions import (
    ParticipantSession,
    participant_sessions,
)

AGENTS = ("RB", "RL", "RLFT")
DECISION_S = 5.0  # simulated seconds per env step (rlformulate.envs.matb.DECISION_S)


@dataclass(frozen=True)
class Block:
    condition: str
    start_step: int  # first decision of the block
    end_step: int  # one past its last decision


def block_schedule(cfg: OnlineEvalConfig) -> list[Block]:
    """The session's blocks as ranges of decisions: (condition, first step, one past the last)."""
    per_block = int(round(cfg.session.block_s / DECISION_S))
    return [Block(c, i * per_block, (i + 1) * per_block) for i, c in enumerate(cfg.session.schedule)]


def plan_sessions(cfg: OnlineEvalConfig) -> list[ParticipantSession]:
    """Every session of the study, participant by participant, in the order each participant does them."""
    return participant_sessions(cfg.participants.n, cfg.participants.first_id, list(cfg.agents.second), cfg.seed)


def session_key(cfg: OnlineEvalConfig, s: ParticipantSession, fingerprint: str, policy: dict,
                tracking_uri: str = "") -> str:
    """Stable id of everything a session's result depends on; a finished session with this key is reused."""
    payload = {"study": cfg.name, "session": s.to_dict(), "schedule": cfg.session.model_dump(), "seed": cfg.seed,
               "rb": cfg.agents.rb.model_dump(), "version": cache_version(), "tracking_uri": tracking_uri}
    if s.agent in ("RL", "RLFT"):
        payload["policy"] = [policy.get("reference"), policy.get("fingerprint")]
    if s.agent == "RLFT":
        payload.update(dataset=fingerprint, finetune=cfg.agents.finetune.model_dump(), reward=cfg.reward.model_dump(),
                       gamma=cfg.gamma)
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]


def check_policy_features(handle: PolicyHandle, field: str = "agents.rl") -> None:
    """The RL policy must see features the simulator observes (or derived ones computed from them). Raises ConfigError."""
    from rlformulate.envs.matb import FEATURES

    derived = {d["name"] for d in handle.derived}
    missing = [f for f in handle.features if f not in FEATURES and f not in derived]
    if missing:
        raise ConfigError(f"{field}: policy {handle.reference!r} sees features {missing} that the MATB-II simulator "
                          "does not observe; give the champion of a MATB state-space study")


def resolve_rl_agent(cfg: OnlineEvalConfig, dataset: LoggedDataset, tracking_uri: str, study_dir: Path) -> dict:
    """The RL agent's policy (``agents.rl``) as a handle dict. Raises ConfigError naming ``agents.rl``."""
    try:
        handle = resolve_reference(cfg.agents.rl, dataset, tracking_uri, Path(study_dir) / "references")
    except ConfigError as exc:
        raise ConfigError(f"agents.rl: {exc}; run the state-space study that registers it first, into the same "
                          "MLflow store") from None
    check_policy_features(handle)
    return handle.to_dict()


def validate_online_eval(cfg: OnlineEvalConfig) -> str:
    """Check the config against its dataset's schema; the RL reference is resolved when the study runs."""
    schema, where = dataset_schema(cfg.dataset)
    build_reward(cfg.reward, schema.reward_components)
    sessions = plan_sessions(cfg)
    counts = {a: sum(s.agent == a for s in sessions) for a in AGENTS}
    blocks = block_schedule(cfg)
    return (f"dataset {where}; {cfg.participants.n} participants, {len(sessions)} sessions "
            f"({', '.join(f'{a} {n}' for a, n in counts.items())}); {len(blocks)} blocks of "
            f"{cfg.session.block_s:g} s ({'-'.join(cfg.session.schedule)}); RL agent {cfg.agents.rl}")


def describe_online_eval(cfg: OnlineEvalConfig, dataset: LoggedDataset, tracking_uri: str, policy: dict):
    """(session keys, parent-run params) for ``session.open_session``."""
    sessions = plan_sessions(cfg)
    keys = {s.name: session_key(cfg, s, dataset.fingerprint, policy, tracking_uri) for s in sessions}
    params = {"participants": cfg.participants.n, "first_participant": cfg.participants.first_id,
              "schedule": "-".join(cfg.session.schedule), "block_s": cfg.session.block_s, "rl": cfg.agents.rl,
              "rl.fingerprint": policy.get("fingerprint"), "finetune.n_steps": cfg.agents.finetune.n_steps,
              "sessions": ",".join(keys)}
    return keys, params


def open_online_eval_session(cfg: OnlineEvalConfig, dataset: LoggedDataset, policy: dict, tracking_uri: str,
                             artifact_root: str | None, study_dir: Path, flow_run: FlowRun = FlowRun(),
                             parent_run_id: str | None = None) -> StudySession:
    """``session.open_session`` for an online study: the parent run of the study, its sessions as candidates."""
    info = open_session(cfg, dataset, tracking_uri, artifact_root, Path(study_dir), flow_run, parent_run_id,
                        describe=partial(describe_online_eval, policy=policy))
    tracking.log_dict(tracking_uri, info.parent_run_id, {"rl": policy, "sessions": [
        s.to_dict() for s in plan_sessions(cfg)]}, "sessions.json")
    return info
