"""Pydantic model of the MATB-II online study (``kind: online_eval``): the paper's section "Online Evaluation".

Simulated participants each do two sessions: one with the rule-based agent (RB) and one with
either the RL agent (the champion of a MATB state-space study) or RLFT (the same agent,
fine-tuned with CQL after every block). Which of RL / RLFT, and which session comes first, are
drawn with the study seed, balanced over the participants.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from rlformulate.config.sections import RewardConfig, StrictModel, StudyBase
from rlformulate.policies.references import parse_reference
from rlformulate.studies.online_eval.sessions import participant_sessions

CONDITIONS = ("UL", "NL", "OL")
PAPER_SCHEDULE = ["OL", "UL", "OL", "NL", "UL", "NL", "OL"]


class ParticipantsConfig(StrictModel):
    """The simulated participants (their operator parameters are drawn from their ids, as the collector's are)."""

    n: int = Field(19, ge=1, description="Simulated participants (the paper's online study had 19).")
    first_id: int = Field(
        1000, ge=0, description="Id of the first participant (ids are consecutive). Each id draws the operator's "
        "skill, workload sensitivity, physiology, ... from fixed distributions (rlformulate.envs.matb.operator."
        "Participant.draw); keep them apart from the logged data's participants (0.. by default)."
    )


class SessionConfig(StrictModel):
    """One session: the paper's blocks, 7.5 minutes each."""

    schedule: list[Literal["UL", "NL", "OL"]] = Field(
        default_factory=lambda: list(PAPER_SCHEDULE),
        min_length=1, description="Workload condition of each block, in order (the paper: OL-UL-OL-NL-UL-NL-OL).",
    )
    block_s: float = Field(
        450.0, ge=5, description="Block length in simulated seconds, a multiple of 5 (one decision = 5 s); "
        "450 = the paper's 7.5 minutes.",
    )

    @field_validator("block_s")
    @classmethod
    def _decisions(cls, value: float) -> float:
        if abs(value / 5.0 - round(value / 5.0)) > 1e-9:
            raise ValueError(f"{value:g} s is not a multiple of the 5 s decision step")
        return value


class RuleBasedConfig(StrictModel):
    """The paper's rule-based agent (rlformulate.envs.matb.rule_based_action)."""

    threshold: float = Field(33.0, description="Automate when the estimated overall workload is at least this.")
    release: float = Field(3.0, ge=0, description="Hysteresis: an automation stays on down to threshold - release.")


class FinetuneConfig(StrictModel):
    """RLFT: CQL fine-tuning of the RL agent after every block (the champion's own CQL settings carry over)."""

    n_steps: int = Field(500, ge=1, description="CQL gradient steps after each block (the fine-tuning budget).")
    n_steps_per_epoch: int = Field(500, ge=1, description="Steps per epoch of each fine-tuning (the last epoch's loss is logged).")
    trainer: Literal["fast", "d3rlpy"] = Field("fast", description="'fast' (tensor-backed sampling) or stock d3rlpy.")
    session_repeat: int = Field(
        1, ge=1, description="How many times the session's own transitions enter the fine-tuning data (1 = as "
        "often as each logged transition).",
    )

    @model_validator(mode="after")
    def _epochs(self) -> FinetuneConfig:
        if self.n_steps_per_epoch > self.n_steps:
            raise ValueError("n_steps_per_epoch must be <= n_steps (d3rlpy would train zero steps)")
        return self


class AgentsConfig(StrictModel):
    """The agents the participants meet."""

    rl: str = Field(
        description="The RL agent: the champion of a MATB state-space study, 'models:/<study>-policy@champion' "
        "(or '@best-trained', its best trained candidate, also when its random baseline won; or "
        "'study:<study-dir>/<candidate>'). It sees the features its policy.json names, taken from the "
        "simulator's observation as the state-space study took them from the logged table.",
    )
    rb: RuleBasedConfig = Field(default_factory=RuleBasedConfig, description="The rule-based agent (RB).")
    finetune: FinetuneConfig = Field(default_factory=FinetuneConfig, description="RLFT's fine-tuning budget.")
    second: list[Literal["RL", "RLFT"]] = Field(
        default_factory=lambda: ["RL", "RLFT"], min_length=1,
        description="The agents besides RB, one per participant, dealt out in equal shares (random, seeded); "
        "['RL'] or ['RLFT'] gives every participant the same one.",
    )

    @field_validator("rl")
    @classmethod
    def _reference(cls, value: str) -> str:
        ref = parse_reference(value)  # ValueError names the reference and the problem
        if ref.kind not in ("models", "study"):
            raise ValueError(f"policy reference {value!r}: the RL agent is a trained champion, "
                             "'models:/<name>@<alias>' or 'study:<study-dir>/<candidate>'")
        return value

    @field_validator("second")
    @classmethod
    def _distinct(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError("an agent is listed twice")
        return value


class OnlineEvalConfig(StudyBase):
    """The MATB-II online study (``kind: online_eval``)."""

    kind: Literal["online_eval"] = Field(description="Study kind: one page per kind in the docs (docs/studies/).")
    participants: ParticipantsConfig = Field(default_factory=ParticipantsConfig, description="Simulated participants.")
    session: SessionConfig = Field(default_factory=SessionConfig, description="The blocks of each session.")
    agents: AgentsConfig = Field(description="RB, RL and RLFT.")
    reward: RewardConfig = Field(
        default_factory=RewardConfig,
        description="The reward RLFT fine-tunes with (over the logged and the session's reward components); "
        "the state-space study's reward (r3 for MATB).",
    )

    @model_validator(mode="after")
    def _matb(self) -> OnlineEvalConfig:
        if self.dataset.source != "matb":
            raise ValueError("dataset.source: an online study runs in the MATB-II simulator; give the MATB data the "
                             "RL agent was trained on (source: matb, as in its state-space study)")
        return self

    @property
    def candidates(self) -> list:
        """What ``rlformulate`` treats as candidates elsewhere: here, the participant sessions."""
        return participant_sessions(self.participants.n, self.participants.first_id, list(self.agents.second),
                                    self.seed)
