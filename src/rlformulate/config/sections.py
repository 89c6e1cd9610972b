"""Pydantic models of the config sections every study kind shares (each kind's own model lives in its package)."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from rlformulate.config.collect import CollectConfig, MATBCollectConfig

MAX_SEED = 2**32 - 1  # d3rlpy.seed seeds numpy's legacy generator, which takes 0 .. 2**32 - 1
PositiveInt = Annotated[int, Field(ge=1)]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def non_finite_path(data: Any, prefix: str = "") -> tuple[str, float] | None:
    """The dotted path and value of the first NaN or infinite number in a config mapping, if any."""
    if isinstance(data, float) and not math.isfinite(data):
        return prefix, data
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list | tuple) else ()
    for key, value in items:
        found = non_finite_path(value, f"{prefix}.{key}" if prefix else str(key))
        if found:
            return found
    return None


class TableSchemaConfig(StrictModel):
    """Column roles of a logged table. Built-in collectors write it as ``schema.json``.

    For your own file (``source: file``) the optional roles (``terminal``, ``truncated``,
    ``propensity``, ``behavior_policy``) may be absent from the file unless the config names them.
    """

    features: dict[str, list[str]] = Field(
        description="Feature groups: group name -> feature columns, e.g. {task: [tracking_err], physio: [hr]}."
    )
    reward_components: list[str] = Field(
        min_length=1, description="Reward component names; column = component_prefix + name."
    )
    component_prefix: str = Field("r.", description="Prefix of reward component columns; \"\" = named as they are.")
    episode: str = Field("episode", description="Episode id column (any type; rows of an episode may interleave).")
    step: str = Field("step", description="Step-within-episode column: strictly increasing within an episode.")
    order_by: str | None = Field(
        None, description="Instead of `step`: any sortable column (e.g. a timestamp) that orders an episode's rows "
        "(source: file)."
    )
    action: str = Field(
        "action", description="Action column: integers 0..action_size-1, or labels (mapped to 0..K-1 in sorted "
        "order, or in `action_labels` order; the mapping is recorded with the fingerprint)."
    )
    action_labels: list[str] | None = Field(
        None, description="The action labels in index order. Default: the labels found, sorted (source: file)."
    )
    terminal: str = Field(
        "terminal", description="True when the episode terminated after this step. If the file has no such "
        "column, an episode's last step is a timeout."
    )
    truncated: str = Field(
        "truncated", description="True when the episode was cut (time limit) after this step. If absent, an "
        "episode's last step that is not terminal is truncated."
    )
    propensity: str | None = Field(
        "behavior_prob", description="Behaviour policy's probability of the logged action, if known."
    )
    behavior_policy: str | None = Field("behavior_policy", description="Behaviour policy id column, if any.")
    action_size: int | None = Field(
        None, ge=2, description="Number of discrete actions. Default: inferred (the labels, or largest action + 1); "
        "an error if a given value disagrees with the data."
    )

    @model_validator(mode="after")
    def _roles_distinct(self) -> TableSchemaConfig:
        if self.order_by is not None and "step" in self.model_fields_set:
            raise ValueError("give either schema.step or schema.order_by, not both")
        if self.action_labels is not None and len(set(self.action_labels)) != len(self.action_labels):
            raise ValueError("schema.action_labels: a label is listed twice")
        seen: dict[str, str] = {}
        roles = [("features." + g, c) for g, cols in self.features.items() for c in cols]
        roles += [("reward_components", self.component_prefix + c) for c in self.reward_components]
        roles += [(r, getattr(self, r)) for r in ("episode", "order_by", "action", "propensity")]
        for role, column in roles:
            if column is None:
                continue
            if column in seen:
                raise ValueError(f"schema: column {column!r} is named twice, by {seen[column]} and by {role}")
            seen[column] = role
        return self


def _collector_of(value) -> str:
    env = value.get("env", "") if isinstance(value, dict) else getattr(value, "env", "")
    return "matb" if str(env).startswith("rlformulate/MATB") else "lunarlander"


class DatasetConfig(StrictModel):
    """Where the logged table comes from: a built-in collector, or your own file."""

    source: Literal["lunarlander", "matb", "file", "minari"] = Field(
        description="'lunarlander' or 'matb' collect with a built-in collector; 'file' loads Parquet or CSV; "
        "'minari' reads a local Minari dataset (features obs_0.., one reward component `reward`)."
    )
    collect: Annotated[
        Union[Annotated[CollectConfig, Tag("lunarlander")], Annotated[MATBCollectConfig, Tag("matb")]],
        Discriminator(_collector_of),
    ] | None = Field(None, description="Collector settings (source: lunarlander or matb); `env` names the simulator.")
    path: Path | None = Field(
        None, description="Parquet or CSV file (source: file); a local Minari dataset id or its directory (source: minari)."
    )
    table_schema: TableSchemaConfig | None = Field(
        None,
        alias="schema",
        description="Column roles (source: file). Defaults to the schema.json next to the file.",
    )
    on_invalid: Literal["fail", "drop_episodes"] = Field(
        "fail", description="Non-numeric or non-finite feature or reward values (source: file): 'fail' rejects the "
        "file; 'drop_episodes' drops the episodes that have them."
    )
    max_actions: int = Field(
        50, ge=2, description="Most distinct actions (labels) a file may have (source: file): more is rejected."
    )

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="after")
    def _source_fields(self) -> DatasetConfig:
        if self.source in ("lunarlander", "matb") and self.collect is None:
            raise ValueError(f"dataset.collect is required when dataset.source is '{self.source}'")
        if self.collect is not None and _collector_of(self.collect) != self.source:
            raise ValueError(f"dataset.collect.env {self.collect.env!r} does not belong to source '{self.source}'")
        if self.source in ("file", "minari") and self.path is None:
            raise ValueError(f"dataset.path is required when dataset.source is '{self.source}'")
        if self.source == "minari" and self.table_schema is not None:
            raise ValueError("dataset.schema: a Minari dataset's columns are fixed (obs_0.., action, reward); "
                             "remove dataset.schema, or export it to parquet and use source: file")
        return self


NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"
"""A name that becomes a path component (study, reward, trained policy): no separators, no leading dot."""
CANDIDATE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$"
"""The same with ``+``: candidates generated by ``from_groups`` are named after their groups (task+physio)."""


class DerivedFeatureConfig(StrictModel):
    """A feature computed from the logged row (and, online, from the observation)."""

    name: str = Field(description="Name of the new feature column.")
    transform: str = Field(description="Registered transform, e.g. 'gaussian_noise' or 'affine'.")
    params: dict[str, Any] = Field(default_factory=dict, description="Transform parameters.")


class CandidateConfig(StrictModel):
    """One candidate state space: base features plus derived features."""

    name: str = Field(pattern=CANDIDATE_PATTERN, description="Candidate name, e.g. S_orig (a path component).")
    policy: Literal["cql", "random"] = Field(
        "cql", description="'cql' trains an offline agent on the space; 'random' is the uniform baseline (no training)."
    )
    features: list[str] = Field(default_factory=list, description="Base feature columns of the logged table.")
    groups: list[str] = Field(default_factory=list, description="Feature groups to include whole.")
    derived: list[DerivedFeatureConfig] = Field(default_factory=list, description="Derived features.")
    train: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of the study's `train` settings for this candidate only."
    )


class FeatureGroupConfig(StrictModel):
    """A feature group of the study's own (``candidates.groups``): base columns and derived features."""

    features: list[str] = Field(default_factory=list, description="Base feature columns of the logged table.")
    derived: list[DerivedFeatureConfig] = Field(default_factory=list, description="Derived features.")


class GroupCandidatesConfig(StrictModel):
    """``candidates: {from_groups: ...}``: one candidate state space per combination of feature groups."""

    from_groups: Literal["all_combinations"] | list[list[str]] = Field(
        description="'all_combinations': every non-empty combination of the dataset's feature groups; or a list of "
        "group lists, e.g. [[task], [task, physio]]: exactly those. Each candidate is named after its groups "
        "(task+physio)."
    )
    include_random: bool = Field(False, description="Also the uniform-random baseline, named 'random'.")
    groups: dict[str, FeatureGroupConfig] | None = Field(
        None, description="Feature groups of the study's own, in order (e.g. {position: {features: [x, y]}, noise: "
        "{derived: [...]}}), used instead of the dataset's groups. Default: the dataset's groups."
    )


class RewardConfig(StrictModel):
    """The reward as a weighted sum of logged reward components."""

    name: str = Field("f", pattern=NAME_PATTERN, description="Reward function name (a path component).")
    weights: dict[str, float] | None = Field(
        None, description="Component -> weight. Default: every component with weight 1."
    )


COMPILE_AUTO_MIN_STEPS = 30_000
"""``compile: auto`` compiles fits of at least this many steps (break-even of a cold compile)."""

CompileOption = Annotated[bool | Literal["auto"], Field(
    description="torch.compile of d3rlpy's loss code (trainer 'fast' only): true, false, or 'auto' = "
                f"when n_steps >= {COMPILE_AUTO_MIN_STEPS:,} (a cold compile costs about 15 s; docs/performance.md)."
)]


# The fields of the fit settings whose default or description is each model's own: type, bounds and
# meaning here, the rest where CQLConfig and FQEConfig declare them again (in the base's place).
StepsPerEpoch = Annotated[int, Field(ge=1)]
LearningRate = Annotated[float, Field(gt=0, description="Adam learning rate.")]
TargetUpdateInterval = Annotated[int, Field(ge=1, description="Hard target-network update period, in steps.")]


class _FitSettings(StrictModel):
    """The settings a d3rlpy fit of CQL and of FQE share, and their checks.

    ``n_steps_per_epoch`` (its description), ``learning_rate`` and ``target_update_interval`` (their
    defaults) are each model's own.
    """

    n_steps: int = Field(20_000, ge=1, description="Gradient steps.")
    n_steps_per_epoch: StepsPerEpoch
    learning_rate: LearningRate
    batch_size: int = Field(128, ge=1, description="Mini-batch size.")
    target_update_interval: TargetUpdateInterval
    hidden_units: list[PositiveInt] = Field([256, 256], min_length=1, description="MLP hidden layer sizes (ReLU).")
    trainer: Literal["fast", "d3rlpy"] = Field(
        "fast", description="'fast': d3rlpy's updates with tensor-backed batch sampling (docs/performance.md); 'd3rlpy': stock fit."
    )
    compile: CompileOption = "auto"

    @model_validator(mode="after")
    def _consistent(self):
        if self.n_steps_per_epoch > self.n_steps:
            raise ValueError("n_steps_per_epoch must be <= n_steps (d3rlpy would train zero steps)")
        if self.compile is True and self.trainer != "fast":
            raise ValueError("compile: true needs trainer: fast (stock d3rlpy compiles on CUDA only)")
        return self

    @property
    def compiled(self) -> bool:
        """Whether the fit runs compiled (``compile`` resolved against ``n_steps``)."""
        if self.trainer != "fast":
            return False
        return self.n_steps >= COMPILE_AUTO_MIN_STEPS if self.compile == "auto" else self.compile


class CQLConfig(_FitSettings):
    """d3rlpy DiscreteCQL settings for the per-candidate offline agent."""

    n_steps_per_epoch: StepsPerEpoch = Field(2_000, description="Steps per epoch (one metrics point each).")
    learning_rate: LearningRate = 5e-5
    target_update_interval: TargetUpdateInterval = 2_000
    alpha: float = Field(1.0, ge=0, description="Weight of the conservative (logsumexp) term.")


class FQESetting(StrictModel):
    """One setting of FQE's selection grid: overrides of ``ope.fqe`` (unset fields keep its value)."""

    name: str | None = Field(None, pattern=r"^[A-Za-z0-9_.-]+$",
                             description="Name in MLflow keys (fqe.select.<name>.score); default from the overrides.")
    learning_rate: float | None = Field(None, gt=0, description="Adam learning rate.")
    target_update_interval: int | None = Field(None, ge=1, description="Hard target-network update period, in steps.")
    n_steps: int | None = Field(None, ge=1, description="Gradient steps.")
    batch_size: int | None = Field(None, ge=1, description="Mini-batch size.")
    hidden_units: list[PositiveInt] | None = Field(None, min_length=1, description="MLP hidden layer sizes.")

    def overrides(self) -> dict:
        return {k: v for k, v in self.model_dump(exclude={"name"}).items() if v is not None}


class FQESelectConfig(StrictModel):
    """FQE's settings chosen per policy from the data: the held-out TD error of each setting (``rlformulate.ope.fqe.select``)."""

    grid: list[FQESetting] = Field(..., min_length=2, description="Settings to score (overrides of ope.fqe).")
    holdout: float = Field(0.2, gt=0, lt=1, description="Share of the episodes held out to score the settings.")
    score: Literal["bvft", "td"] = Field(
        "bvft", description="'bvft': Zhang & Jiang's (2021) Bellman error in the pair's value grid (the backups' noise "
        "averaged out); 'td': the mean squared one-sample TD error, which favours Q-functions whose backups vary little."
    )


class FQEConfig(_FitSettings):
    """d3rlpy DiscreteFQE settings, fitted on the union state space over the full dataset."""

    n_steps_per_epoch: StepsPerEpoch = Field(2_000, description="Steps per epoch; the initial-state value is logged each epoch.")
    learning_rate: LearningRate = 1e-4
    target_update_interval: TargetUpdateInterval = 100
    loss: Literal["huber", "squared"] = Field(
        "huber", description="FQE's regression loss: 'huber' (d3rlpy's, beta 1) or 'squared', the least-squares "
        "regression FQE is defined by (its fixed point is Q^pi; Huber's leans to the median of rare large rewards)."
    )
    target_tau: float | None = Field(
        None, gt=0, le=1, description="Soft target updates: Polyak-average the target network by this much after "
        "every step (target_update_interval is then ignored); null: hard copies every target_update_interval steps."
    )
    weight_decay: float = Field(0.0, ge=0, description="L2 penalty of FQE's Adam on the Q-network's weights.")
    lr_schedule: Literal["constant", "cosine"] = Field(
        "constant", description="FQE's learning rate over the fit: 'constant' (d3rlpy's default), or 'cosine', "
        "annealed from learning_rate to 0 over n_steps (d3rlpy's CosineAnnealingLRFactory, T_max n_steps), so the "
        "last epochs average the regression's noise out instead of ending on one noisy iterate. Its end settles "
        "because the steps shrink: the convergence check then says the fit stopped moving, not that it is right."
    )
    layer_norm: bool = Field(
        False, description="LayerNorm after each hidden layer of FQE's Q-network (d3rlpy's use_layer_norm), which "
        "keeps TD regression from diverging off-policy (Yue et al. 2023; Gallici et al. 2024). false: d3rlpy's MLP."
    )
    standardize: bool = Field(
        False, description="Z-score each of FQE's input columns over the logged rows (the evaluated policies still "
        "read the raw observations). Inputs of very different scales (MATB: 0/1 flags to tank levels in thousands) "
        "otherwise leave the small columns unused."
    )
    time_feature: bool = Field(
        False, description="Append the logged step within the episode to FQE's inputs, so it fits Q(s, t, a): for "
        "sessions with a schedule, where a state's value depends on where in the session it is. The policies never "
        "see it. State-space and reward studies."
    )
    ensemble: int = Field(
        1, ge=1, description="FQE fits per policy, each on a bootstrap resample of the episodes with its own seed; "
        "their spread joins the interval (and so the lower-bound rule). 1: one fit on all data, initial-state error only."
    )
    ensemble_mode: Literal["batched", "sequential"] = Field(
        "batched", description="How ensemble > 1 fits train: 'batched', all K in one stacked model (torch.func "
        "vmap; about the cost of 1-2 fits), or 'sequential', one d3rlpy fit after another. They agree to float rounding."
    )
    pessimism: float = Field(
        0.0, ge=0, description="Pessimistic target from the ensemble's spread (beta): every member regresses on "
        "r + gamma (mean - beta std) of the K target networks' values at its s' (a shared pessimistic target, "
        "Ghasemipour et al. 2022); needs ensemble >= 2 and ensemble_mode batched. 0: each member's own target."
    )
    prior_scale: float = Field(
        0.0, ge=0, description="Randomized prior functions (Osband et al. 2018): each ensemble member's Q is its "
        "network plus prior_scale times a fixed random network of its own, so the members disagree where the data "
        "does not pin Q down (bootstrap members alone extrapolate alike); needs ensemble >= 2 and ensemble_mode "
        "batched, and not pessimism. 0: no prior."
    )
    select: FQESelectConfig | None = Field(
        None, description="Choose these settings per policy from a grid, scored on held-out episodes (BVFT or TD "
        "error; no ground truth); null: use them as set."
    )
    convergence_window: int = Field(
        3, ge=2, description="Epochs over which FQE's mean V(s0) must have settled (the convergence check)."
    )
    convergence_tolerance: float = Field(
        0.05, gt=0, description="Largest relative movement of mean V(s0) over the last `convergence_window` "
        "epochs, (max - min) / max(|last|, 1), for FQE to count as converged; otherwise a warning."
    )

    @field_validator("pessimism", "prior_scale")
    @classmethod
    def _needs_batched_ensemble(cls, value: float, info: ValidationInfo) -> float:
        """pessimism and prior_scale act on the batched ensemble's members, and do not combine."""
        why = {"pessimism": "the spread is over the batched ensemble's members",
               "prior_scale": "each member of the batched ensemble gets its own prior"}[info.field_name]
        if value > 0 and (info.data.get("ensemble", 1) < 2 or info.data.get("ensemble_mode") != "batched"):
            raise ValueError(f"{info.field_name} {value:g} > 0 needs ensemble >= 2 and ensemble_mode batched ({why}); "
                             f"got ensemble {info.data.get('ensemble')}, ensemble_mode {info.data.get('ensemble_mode')}")
        if info.field_name == "prior_scale" and value > 0 and info.data.get("pessimism", 0) > 0:
            raise ValueError(f"prior_scale {value:g} > 0 does not combine with pessimism "
                             f"{info.data.get('pessimism'):g} > 0; set one of them to 0")
        return value


class BootstrapConfig(StrictModel):
    n_resamples: int = Field(2_000, ge=100, description="Bootstrap resamples of the initial states.")
    confidence: float = Field(0.95, gt=0, lt=1, description="Two-sided confidence level.")
    p_best_replicates: int = Field(
        1_000, ge=100, description="Paired bootstrap replicates of each candidate's FQE value behind P(best), the "
        "probability that it is best (state-space studies; its standard error is at most 0.5/sqrt(this)).")
    cluster: str | None = Field(
        None, min_length=1, description="A column of the logged table that groups episodes (e.g. participant): the "
        "FQE ensemble's fits resample whole clusters, and the intervals and P(best) resample clusters of initial "
        "states, so they hold the spread between clusters (the value then weighs the clusters equally). None: "
        "episodes are the unit. Use it when the logged episodes come from a few people and the policy will meet new "
        "ones.")


class OPEConfig(StrictModel):
    fqe: FQEConfig = Field(default_factory=FQEConfig, description="Fitted Q Evaluation.")
    bootstrap: BootstrapConfig = Field(default_factory=BootstrapConfig, description="Confidence intervals.")


class GroundTruthConfig(StrictModel):
    """Greedy rollouts of each candidate's policy in the simulator."""

    enabled: bool = Field(True, description="Roll out each policy to measure its true return.")
    env: Literal["LunarLander-v3", "rlformulate/MATB-v0"] = Field("LunarLander-v3", description="Simulator id.")
    episodes: int = Field(30, ge=1, description="Rollout episodes per candidate.")
    n_envs: int = Field(8, ge=1, description="Environments stepped in lockstep (batched inference).")
    max_episode_steps: int = Field(1000, ge=1, description="Time limit per episode.")
    seed: int = Field(10_000, ge=0, le=MAX_SEED, description="Seed of the rollout episodes (distinct from the data's).")


class SelectionConfig(StrictModel):
    rule: Literal["argmax", "lower_bound"] = Field(
        "argmax", description="'argmax' of the estimate, or of its lower confidence bound."
    )
    estimator: str = Field("fqe", description="OPE estimator the rule ranks by.")


class DaskConfig(StrictModel):
    """Where ``task_runner: dask`` runs the candidates (prefect-dask's DaskTaskRunner)."""

    address: str | None = Field(
        None, description="Scheduler address of an existing Dask cluster, e.g. tcp://host:8786; null starts a "
        "local cluster of worker processes for the run."
    )
    n_workers: int | None = Field(
        None, ge=1, description="Worker processes of the local cluster. Default: runtime.max_workers or the cores."
    )
    threads_per_worker: int = Field(1, ge=1, description="Threads per local worker (one candidate at a time each).")


class RuntimeConfig(StrictModel):
    task_runner: Literal["process", "thread", "dask"] = Field(
        "process", description="'process': candidates train in worker processes (CPU-bound); 'thread': one at a "
        "time in a thread of the flow's process (threads share numpy's and torch's random generators); "
        "'dask': on a Dask cluster (runtime.dask; needs the dask extra)."
    )
    dask: DaskConfig = Field(default_factory=DaskConfig, description="The Dask cluster of task_runner: dask.")
    max_workers: int | None = Field(None, ge=1, description="Candidates evaluated at once. Default: the number of cores.")
    torch_threads: int = Field(1, ge=1, description="torch intra-op threads per worker.")
    retries: int = Field(0, ge=0, description="Retries of a failed candidate task (a diverged candidate fails again).")
    retry_delay_seconds: list[float] = Field([10.0, 60.0], description="Backoff between retries (last value repeats).")
    show_progress: bool = Field(
        True, description="Progress bars on long work, on a terminal; piped or CI output gets log lines instead."
    )
    log_timings: bool = Field(
        False, description="Also log d3rlpy's time_* metrics (batch sampling, update) to MLflow; off, so that the "
        "compare view opens on the losses and estimates."
    )

    def workers(self) -> int:
        return self.max_workers or os.cpu_count() or 1

    def bars(self) -> bool:
        """Whether to draw progress bars: asked for, and stderr is a terminal (no carriage returns in logs)."""
        return self.show_progress and sys.stderr.isatty()


class StudyBase(StrictModel):
    """What every study kind has: a name, the data, OPE, ground truth and runtime settings."""

    name: str = Field(pattern=NAME_PATTERN, description="Study name (MLflow experiment, output dir).")
    seed: int = Field(0, ge=0, le=MAX_SEED, description="Seed of training, FQE and derived features.")
    gamma: float = Field(0.99, gt=0, le=1, description="Discount used by CQL, FQE and discounted ground truth.")
    dataset: DatasetConfig = Field(description="The logged data.")
    ope: OPEConfig = Field(default_factory=OPEConfig, description="Off-policy evaluation.")
    ground_truth: GroundTruthConfig = Field(default_factory=GroundTruthConfig, description="Ground truth.")
    runtime: RuntimeConfig = Field(default_factory=RuntimeConfig, description="Parallelism and display.")

    @model_validator(mode="before")
    @classmethod
    def _finite_numbers(cls, data: Any) -> Any:
        """No NaN or infinity anywhere, in sections of ours or not (collector, transform params)."""
        found = non_finite_path(data)
        if found:
            raise ValueError(f"{found[0]}: {found[1]} is not a finite number")
        return data
