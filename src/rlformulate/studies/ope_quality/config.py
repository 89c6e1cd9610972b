"""Pydantic model of an OPE-quality study (``kind: ope_quality``): every estimator against ground truth.

A set of named policies (references to existing policies, or CQL agents the study trains on a
fraction of the data) is valued by every registered OPE estimator with bootstrap intervals, and
rolled out in the simulator. Each estimator is then scored against the *discounted* ground truth
over the policies: rank correlation, regret@1 and errors (the paper's table "Off-Policy
Evaluation performance on Lunar Lander", redone).
"""

from __future__ import annotations

from typing import Literal

from pydantic import (
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from rlformulate.config.sections import (
    CandidateConfig,
    CQLConfig,
    OPEConfig,
    RewardConfig,
    StrictModel,
    StudyBase,
)
from rlformulate.ope.estimators import estimator_names
from rlformulate.policies.references import parse_reference


def _all_estimators() -> list[str]:
    return estimator_names()


class PolicyTrainConfig(StrictModel):
    """CQL trained by the study on the state space, on a fraction of the logged episodes.

    Every key besides ``data_fraction`` overrides the study's ``train`` (CQL) settings, e.g.
    ``{data_fraction: 0.05, n_steps: 2000}``.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    data_fraction: float = Field(
        1.0, gt=0, le=1,
        description="Fraction of the logged episodes it trains on (whole episodes, drawn with the study seed "
        "and the policy's name). Other keys override the study's `train` settings.",
    )

    @property
    def overrides(self) -> dict:
        """The CQL overrides (every key but ``data_fraction``)."""
        return dict(self.model_extra or {})


class PolicySpecConfig(StrictModel):
    """One evaluated policy: a reference to an existing policy, or one the study trains."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", description="Policy name (column of the table).")
    reference: str | None = Field(
        None,
        description="An existing policy: 'random', 'constant:<action>', 'checkpoint:<name>' (a collection "
        "checkpoint such as checkpoint:ddqn_best), 'models:/<name>@<alias>' or 'study:<study-dir>/<candidate>'.",
    )
    train: PolicyTrainConfig | None = Field(
        None, description="Train CQL here instead: {data_fraction, ...overrides of `train`}."
    )

    @model_validator(mode="after")
    def _one_source(self) -> PolicySpecConfig:
        if (self.reference is None) == (self.train is None):
            raise ValueError(f"policy {self.name!r}: give exactly one of `reference` or `train`")
        if self.reference is not None:
            if parse_reference(self.reference).kind == "train":
                raise ValueError(f"policy {self.name!r}: reference {self.reference!r}: use `train:` "
                                 "settings ({data_fraction: ...}) instead of a train: reference")
        return self


class BehaviorConfig(StrictModel):
    """Where the behaviour policy's probability mu(a_t | s_t) of each logged action comes from."""

    source: Literal["auto", "logged", "model"] = Field(
        "auto",
        description="'logged': the table's propensity column; 'model': a cross-fitted classifier (out-of-fold "
        "log-loss and calibration reported); 'auto': logged when the table has it, else the model.",
    )
    model: Literal["hgb", "logistic"] = Field(
        "hgb", description="Classifier: 'hgb' gradient boosting, 'logistic' multinomial logistic regression."
    )
    folds: int = Field(5, ge=2, description="Cross-fitting folds, by episode: each row is scored by a model fitted "
                       "on the other folds, so no propensity comes from a model that saw its episode.")
    features: Literal["all", "state"] = Field(
        "all", description="'all': the classifier sees every logged feature (what the behaviour policy may have "
        "used); 'state': only the study's state space."
    )
    calibrate: bool = Field(True, description="Temperature-scale each fold's classifier on a quarter of its episodes.")
    min_prob: float = Field(1e-3, gt=0, lt=0.25, description="Floor of the model's probabilities (bounds pi/mu).")


class QualityOPEConfig(OPEConfig):
    """FQE, bootstrap and the estimator suite. Intervals resample whole episodes."""

    estimators: list[str] = Field(
        default_factory=_all_estimators, min_length=1,
        description="Registered estimators: dm (= FQE's Q, the direct method), is, pdis, wis, wpdis, dr, wdr.",
    )
    epsilon: float = Field(
        0.05, ge=0, le=1,
        description="Target policies of the IS family are epsilon-soft: pi(a|s) = eps/A + (1-eps)[a = greedy]. "
        "dm uses the greedy policy itself, as FQE and the rollouts do.",
    )
    clip: float | None = Field(None, gt=0, description="Truncate cumulative importance weights at this value.")
    behavior: BehaviorConfig = Field(default_factory=BehaviorConfig, description="Behaviour-policy probabilities.")

    @field_validator("estimators")
    @classmethod
    def _known(cls, names: list[str]) -> list[str]:
        known = _all_estimators()
        for i, name in enumerate(names):
            if name not in known:
                raise ValueError(f"estimators[{i}]: unknown estimator {name!r}; known: {known}")
        if len(set(names)) != len(names):
            raise ValueError("estimators: an estimator is listed twice")
        return names


class QualitySelectionConfig(StrictModel):
    rule: Literal["argmax", "lower_bound"] = Field(
        "argmax", description="'argmax' of the estimate, or of its lower confidence bound."
    )
    estimator: str = Field("dm", description="Estimator the rule ranks the policies by (one of `ope.estimators`).")


class QualityMetricsConfig(StrictModel):
    relative_error_floor: float = Field(
        1.0, gt=0,
        description="Mean relative error divides |estimate - truth| by max(|truth|, this floor), so a true value "
        "near 0 cannot blow it up (in units of the discounted return).",
    )


class GivenTruthConfig(StrictModel):
    """Each policy's true value, measured outside the logs (its deployment, an A/B test): the truth of a
    system without a simulator. Give ``values`` or a ``file``; policies without a value are not graded."""

    values: dict[str, float] | None = Field(
        None, description="Policy name -> its true discounted value (in the units of the study's reward and gamma)."
    )
    file: str | None = Field(
        None, description="A .csv or .parquet file with one row per policy: its name in `policy_column`, its true "
        "discounted value in `value_column` (a relative path is taken from the working directory, as dataset.path).",
    )
    policy_column: str = Field("policy", description="Column of `file` holding the policy names.")
    value_column: str = Field("value", description="Column of `file` holding the true values.")

    @model_validator(mode="after")
    def _one_source(self) -> GivenTruthConfig:
        if (self.values is None) == (self.file is None):
            raise ValueError("truth: give exactly one of `values` or `file`")
        return self


class OPEQualityStudyConfig(StudyBase):
    """An OPE-quality study (``kind: ope_quality``)."""

    kind: Literal["ope_quality"] = Field(description="Study kind: one page per kind in the docs (docs/studies/).")
    policies: list[PolicySpecConfig] = Field(min_length=1, description="The policies to evaluate, in table order.")
    state: CandidateConfig = Field(
        default_factory=lambda: CandidateConfig(name="S_orig"),
        description="State space FQE, the behaviour model and trained policies see. No features, groups or "
        "derived features: every base feature of the dataset (the 8 Lunar Lander features). `policy`/`train` do not apply.",
    )
    reward: RewardConfig = Field(default_factory=RewardConfig, description="Reward estimated and trained on.")
    train: CQLConfig = Field(default_factory=CQLConfig, description="CQL settings of the policies trained here.")
    ope: QualityOPEConfig = Field(default_factory=QualityOPEConfig, description="Off-policy evaluation.")
    selection: QualitySelectionConfig = Field(default_factory=QualitySelectionConfig, description="Selection rule.")
    quality: QualityMetricsConfig = Field(default_factory=QualityMetricsConfig, description="Quality metrics.")
    truth: GivenTruthConfig | None = Field(
        None, description="The policies' true values given, instead of ground-truth rollouts (your own system, "
        "no simulator): the estimators are graded against them. Needs ground_truth.enabled: false.",
    )

    @model_validator(mode="after")
    def _consistent(self) -> OPEQualityStudyConfig:
        seen: set[str] = set()
        if self.ope.fqe.select is not None:
            raise ValueError("ope.fqe.select: choosing FQE's settings from the data is implemented for state-space "
                             "studies only; remove it or set it to null")
        for i, p in enumerate(self.policies):
            if p.name in seen:
                raise ValueError(f"policies[{i}].name: duplicate policy name {p.name!r}")
            seen.add(p.name)
            if p.train is not None:
                try:
                    self.train_for(p.name)
                except ValidationError as err:
                    first = err.errors()[0]
                    loc = "".join(f".{x}" for x in first["loc"])
                    raise ValueError(f"policies[{i}].train{loc}: {first['msg'].removeprefix('Value error, ')}") from None
        for key in ("policy", "train"):
            default = type(self.state).model_fields[key].get_default(call_default_factory=True)
            if key in self.state.model_fields_set and getattr(self.state, key) != default:  # a saved config sets every field
                raise ValueError(f"state.{key}: does not apply to an ope_quality study (see `policies`)")
        if self.truth is not None:
            if self.ground_truth.enabled:
                raise ValueError("truth: the policies' values are given, so there is nothing to roll out; "
                                 "set ground_truth.enabled: false")
            unknown = sorted(set(self.truth.values or {}) - seen)
            if unknown:
                raise ValueError(f"truth.values: {unknown} are not policies of the study; its policies are "
                                 f"{[p.name for p in self.policies]}")
        if self.selection.estimator not in self.ope.estimators:
            raise ValueError(f"selection.estimator: {self.selection.estimator!r} is not in ope.estimators "
                             f"{self.ope.estimators}")
        return self

    @property
    def candidates(self) -> list[PolicySpecConfig]:
        """The study's candidates are its policies."""
        return self.policies

    def policy(self, name: str) -> PolicySpecConfig:
        return next(p for p in self.policies if p.name == name)

    def train_for(self, name: str) -> CQLConfig:
        """CQL settings of a trained policy: the study's ``train`` with the policy's overrides."""
        return CQLConfig.model_validate({**self.train.model_dump(), **self.policy(name).train.overrides})
