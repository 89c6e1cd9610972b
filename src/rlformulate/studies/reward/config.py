"""Pydantic model of a reward-selection study (``kind: reward``): the paper's separability method.

For every candidate reward (a weighted sum of logged components), FQE values a good policy
(pi+) and a bad one (pi-) on the study's state space; the reward whose standardized value
distributions separate the two best is selected.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from rlformulate.config.sections import (
    CandidateConfig,
    CQLConfig,
    RewardConfig,
    StrictModel,
    StudyBase,
)
from rlformulate.policies.references import parse_reference


class TrainedPolicyConfig(StrictModel):
    """A policy the study trains itself, referenced as ``train:<name>`` (CQL, reward ``policy_reward``)."""

    train: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of the study's `train` settings for this policy only."
    )
    data_fraction: float = Field(
        1.0, gt=0, le=1,
        description="Fraction of the logged episodes it trains on (whole episodes, drawn with the study seed).",
    )


class SeparationConfig(StrictModel):
    """How the two standardized value distributions are compared (see docs/studies/reward.md)."""

    estimator: Literal["histogram", "kde"] = Field(
        "histogram",
        description="'histogram': shared bins over the pooled range + additive smoothing; "
        "'kde': Gaussian KDE (Scott's bandwidth) on a shared grid.",
    )
    n_bins: int = Field(20, ge=2, description="Histogram bins over the pooled range of both distributions.")
    smoothing: float = Field(
        0.5, gt=0, description="Pseudo-count added to every histogram bin, so KL stays finite."
    )
    grid_points: int = Field(512, ge=16, description="KDE grid points over the pooled range +- 3 bandwidths.")


class RewardSelectionConfig(StrictModel):
    rule: Literal["argmax"] = Field("argmax", description="Pick the reward with the largest `metric`.")
    metric: Literal["mean_difference", "js", "kl", "cohens_d"] = Field(
        "mean_difference",
        description="Separation metric ranked by: 'mean_difference' (the paper's rule), 'js', 'kl' or 'cohens_d'.",
    )


class RewardValidationConfig(StrictModel):
    """Beyond the paper: train CQL per reward and roll it out, scored by the task's true return."""

    enabled: bool = Field(False, description="Train and roll out one CQL agent per reward candidate.")
    train: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of the study's `train` settings for these agents."
    )


def _default_policies() -> dict[str, TrainedPolicyConfig]:
    return {"worst": TrainedPolicyConfig(train={"n_steps": 500, "n_steps_per_epoch": 500}, data_fraction=0.1)}


class RewardStudyConfig(StudyBase):
    """A reward-function selection study (``kind: reward``)."""

    kind: Literal["reward"] = Field(description="Study kind: one page per kind in the docs (docs/studies/).")
    state: CandidateConfig = Field(
        default_factory=lambda: CandidateConfig(name="S_orig"),
        description="The state space FQE (and trained policies) see. No features, groups or derived "
        "features: every base feature of the dataset (S_orig). Its `policy` and `train` keys do not apply.",
    )
    rewards: list[RewardConfig] = Field(
        min_length=1, description="Candidate rewards: named weighted sums of logged reward components."
    )
    good: str = Field(
        "train:best",
        description="The good policy pi+: 'random', 'constant:<action>', 'checkpoint:<name>', "
        "'models:/<name>@<alias>', 'study:<study-dir>/<candidate>' or 'train:<name>'.",
    )
    bad: str = Field("train:worst", description="The bad policy pi- (same reference forms as `good`).")
    policies: dict[str, TrainedPolicyConfig] = Field(
        default_factory=_default_policies,
        description="Settings of `train:<name>` policies by name; a name not listed trains with the study's "
        "`train` on all data.",
    )
    policy_reward: RewardConfig = Field(
        default_factory=lambda: RewardConfig(name="f"),
        description="Reward the `train:` policies learn from (default: every component, the env's reward).",
    )
    train: CQLConfig = Field(default_factory=CQLConfig, description="CQL settings of `train:` policies and validation.")
    separation: SeparationConfig = Field(default_factory=SeparationConfig, description="Divergence estimator.")
    selection: RewardSelectionConfig = Field(default_factory=RewardSelectionConfig, description="Selection rule.")
    validation: RewardValidationConfig = Field(
        default_factory=RewardValidationConfig, description="Optional validation by rollouts (beyond the paper)."
    )

    @field_validator("good", "bad")
    @classmethod
    def _reference(cls, value: str) -> str:
        parse_reference(value)  # ValueError names the reference and the problem
        return value

    @model_validator(mode="after")
    def _consistent(self) -> RewardStudyConfig:
        seen: set[str] = set()
        if self.ope.fqe.select is not None:
            raise ValueError("ope.fqe.select: choosing FQE's settings from the data is implemented for state-space "
                             "studies only; remove it or set it to null")
        for i, r in enumerate(self.rewards):
            if r.name in seen:
                raise ValueError(f"rewards[{i}].name: duplicate reward name {r.name!r}")
            seen.add(r.name)
        for key in ("policy", "train"):
            default = type(self.state).model_fields[key].get_default(call_default_factory=True)
            if key in self.state.model_fields_set and getattr(self.state, key) != default:  # a saved config sets every field
                raise ValueError(f"state.{key}: does not apply to a reward study (see `good`, `bad` and `policies`)")
        if self.good == self.bad:
            raise ValueError(f"good and bad are the same policy {self.good!r}; they must differ to separate")
        overrides = {f"policies.{n}.train": p.train for n, p in self.policies.items()}
        overrides["validation.train"] = self.validation.train
        for where, extra in overrides.items():
            try:
                CQLConfig.model_validate({**self.train.model_dump(), **extra})
            except ValidationError as err:
                first = err.errors()[0]
                loc = "".join(f".{p}" for p in first["loc"])
                raise ValueError(f"{where}{loc}: {first['msg'].removeprefix('Value error, ')}") from None
        return self

    @property
    def candidates(self) -> list[RewardConfig]:
        """The study's candidates are its reward functions."""
        return self.rewards

    def train_for(self, overrides: dict[str, Any]) -> CQLConfig:
        """The study's CQL settings with ``overrides`` applied."""
        return CQLConfig.model_validate({**self.train.model_dump(), **overrides})

    def trained_policy(self, name: str) -> TrainedPolicyConfig:
        """Settings of the ``train:<name>`` policy (defaults when not listed in ``policies``)."""
        return self.policies.get(name, TrainedPolicyConfig())
