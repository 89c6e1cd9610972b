"""Configs of the built-in collectors: a Lunar Lander data set (behaviour policies, Double DQN) and a MATB-II one.

They are data, with no collecting code: ``rlformulate.collect`` acts on them.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["BehaviorSpec", "CollectConfig", "DDQNConfig", "DDQN_POLICIES", "MATBCollectConfig", "POLICY_FILES"]

#: ``compile: auto`` compiles DDQN runs of at least this many steps (as for CQL and FQE).
COMPILE_AUTO_MIN_STEPS = 30_000

#: Behaviour policies that need a trained Double DQN.
DDQN_POLICIES: tuple[str, ...] = ("ddqn_avg", "ddqn_best")

#: Checkpoint file of each DDQN behaviour policy, relative to the output directory.
POLICY_FILES: dict[str, str] = {
    "ddqn_best": "policies/ddqn_best.d3",
    "ddqn_avg": "policies/ddqn_avg.d3",
}


class DDQNConfig(BaseModel):
    """Online Double DQN (d3rlpy ``DoubleDQN``) that provides the ``ddqn_*`` behaviours.

    The paper trained DDQN with soft target updates (tau = 0.01). d3rlpy's DoubleDQN
    only has hard updates (``target_update_interval``: a copy every that many gradient
    steps); the fast trainer adds soft updates with ``target_tau``.
    """

    model_config = ConfigDict(extra="forbid")

    n_steps: int = Field(100_000, ge=1, description="Environment steps of online training.")
    n_steps_per_epoch: int = Field(
        10_000,
        ge=1,
        description="Steps per d3rlpy epoch; must be <= n_steps (otherwise d3rlpy trains zero steps).",
    )
    learning_rate: float = Field(5e-5, gt=0, description="Adam learning rate.")
    batch_size: int = Field(128, ge=1, description="Mini-batch size of each gradient step.")
    gamma: float = Field(0.99, gt=0, le=1, description="Discount factor of the TD target.")
    hidden_units: list[int] = Field(
        default_factory=lambda: [256, 256],
        min_length=1,
        description="Hidden layer sizes of the Q-network MLP (VectorEncoderFactory).",
    )
    target_update_interval: int = Field(
        1000,
        ge=1,
        description=(
            "Gradient steps between hard target-network copies (d3rlpy DoubleDQN's own update). "
            "The paper used soft updates (tau=0.01): set target_tau, which replaces these copies."
        ),
    )
    target_tau: float | None = Field(
        None,
        gt=0,
        le=1,
        description=(
            "Soft target updates, target <- (1 - tau) target + tau online after every gradient step "
            "(d3rlpy's soft_sync), as the paper trained (tau=0.01); replaces the hard copies, so "
            "target_update_interval is unused. null: d3rlpy DoubleDQN's hard copies. Trainer 'fast' only."
        ),
    )
    buffer_size: int = Field(100_000, ge=1, description="Capacity of the FIFO replay buffer (transitions).")
    update_start_step: int = Field(1000, ge=0, description="Environment steps before the first gradient step.")
    explore_start: float = Field(1.0, ge=0, le=1, description="Initial epsilon of the linear-decay epsilon-greedy explorer.")
    explore_end: float = Field(0.05, ge=0, le=1, description="Final epsilon of the explorer.")
    explore_decay_steps: int = Field(
        50_000, ge=1, description="Environment steps over which epsilon decays linearly from start to end."
    )
    eval_interval_steps: int = Field(
        5_000, ge=1, description="Environment steps between greedy evaluations (must be <= n_steps)."
    )
    eval_episodes: int = Field(
        5,
        ge=1,
        description=(
            "Greedy episodes per evaluation, the same seeded starts every time; the best checkpoint is "
            "evaluated again on as many fresh starts (collect.json: holdout_return_mean)."
        ),
    )
    avg_checkpoint_step: int = Field(
        20_000,
        ge=1,
        description=(
            "Training step whose model is kept as the 'ddqn_avg' (average-quality) policy, "
            "like the paper's episode-100 model; must be <= n_steps."
        ),
    )

    trainer: Literal["fast", "d3rlpy"] = Field(
        "fast",
        description=(
            "'fast': d3rlpy's DoubleDQN update with envs stepped in lockstep (gymnasium vector env), a "
            "tensor replay and the compiled loss (rlformulate.training.fast.online); 'd3rlpy': stock fit_online."
        ),
    )
    compile: bool | Literal["auto"] = Field(
        "auto",
        description=(
            "torch.compile of d3rlpy's loss code (trainer 'fast' only): true, false, or 'auto' = when "
            f"n_steps >= {COMPILE_AUTO_MIN_STEPS:,} (a cold compile costs about 15 s)."
        ),
    )
    n_envs: int = Field(
        4, ge=1, description="Envs stepped in lockstep (trainer 'fast' only); one gradient step per env step either way."
    )

    @property
    def compiled(self) -> bool:
        """Whether training runs compiled (``compile`` resolved against ``n_steps``)."""
        if self.trainer != "fast":
            return False
        return self.n_steps >= COMPILE_AUTO_MIN_STEPS if self.compile == "auto" else self.compile

    @model_validator(mode="after")
    def _check_steps(self) -> DDQNConfig:
        if self.target_tau is not None and self.trainer != "fast":
            raise ValueError("ddqn.target_tau needs ddqn.trainer: fast (d3rlpy's DoubleDQN has hard target copies only)")
        if self.compile is True and self.trainer != "fast":
            raise ValueError("ddqn.compile: true needs ddqn.trainer: fast (stock d3rlpy compiles on CUDA only)")
        for name in ("n_steps_per_epoch", "eval_interval_steps", "avg_checkpoint_step"):
            value = getattr(self, name)
            if value > self.n_steps:
                raise ValueError(
                    f"ddqn.{name}={value} is larger than ddqn.n_steps={self.n_steps}; "
                    f"set {name} <= n_steps"
                )
        return self


class BehaviorSpec(BaseModel):
    """One behaviour policy and how many episodes to log with it.

    The logged action is epsilon-greedy: with probability ``epsilon`` a uniformly random
    action, otherwise the policy's action. ``random`` is the epsilon = 1 case.
    """

    model_config = ConfigDict(extra="forbid")

    policy: Literal["random", "ddqn_avg", "ddqn_best", "heuristic"] = Field(
        description="Base policy: uniform random, a DDQN checkpoint, or gymnasium's heuristic controller."
    )
    epsilon: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="Probability of replacing the policy's action with a uniform random one (forced to 1 for 'random').",
    )
    episodes: int = Field(ge=1, description="Number of episodes to log with this behaviour.")

    @model_validator(mode="after")
    def _random_is_epsilon_one(self) -> BehaviorSpec:
        if self.policy == "random":
            if "epsilon" in self.model_fields_set and self.epsilon != 1.0:
                raise ValueError(
                    f"behavior policy 'random' is epsilon-greedy with epsilon=1; got "
                    f"epsilon={self.epsilon}: omit epsilon or set it to 1.0"
                )
            self.epsilon = 1.0
        return self


class CollectConfig(BaseModel):
    """What to log: the environment, the seed, and the behaviour policies in order."""

    model_config = ConfigDict(extra="forbid")

    env: Literal["LunarLander-v3"] = Field("LunarLander-v3", description="Gymnasium environment id.")
    seed: int = Field(0, ge=0, description="Seeds DDQN training, evaluation and every logged episode.")
    max_episode_steps: int = Field(1000, ge=1, description="Time limit per episode (truncation).")
    ddqn: DDQNConfig | None = Field(
        None, description="Double DQN training; required when any behaviour uses a ddqn_* policy."
    )
    behavior: list[BehaviorSpec] = Field(
        min_length=1, description="Behaviour policies, logged in this order."
    )

    @model_validator(mode="after")
    def _ddqn_when_needed(self) -> CollectConfig:
        users = [i for i, b in enumerate(self.behavior) if b.policy in DDQN_POLICIES]
        if users and self.ddqn is None:
            raise ValueError(
                f"field 'ddqn' is required because behavior[{users[0]}] uses policy "
                f"'{self.behavior[users[0]].policy}'; add a 'ddqn:' section"
            )
        return self

    @property
    def needs_ddqn(self) -> bool:
        """Whether any behaviour policy is a DDQN checkpoint."""
        return any(b.policy in DDQN_POLICIES for b in self.behavior)


class MATBCollectConfig(BaseModel):
    """What to log from the MATB-II simulator."""

    model_config = ConfigDict(extra="forbid")

    env: Literal["rlformulate/MATB-v0"] = Field("rlformulate/MATB-v0", description="The simulator.")
    seed: int = Field(0, ge=0, description="Seeds participants' sessions and the exploration.")
    participants: int = Field(9, ge=1, description="Simulated participants (the study had 9 for the offline data).")
    first_participant: int = Field(0, ge=0, description="Id of the first participant (ids are consecutive).")
    sessions_per_participant: int = Field(1, ge=1, description="Sessions logged per participant.")
    schedule: list[str] = Field(["OL", "UL", "OL", "NL", "UL", "NL", "OL"],
                                description="Workload condition of each block (UL, NL, OL).")
    block_s: float = Field(450.0, gt=0, description="Block length in seconds (7.5 min in the study).")
    epsilon: float = Field(0.2, ge=0, le=1, description="Probability of a uniform random automation action.")
    threshold: float = Field(33.0, description="Rule-based agent: automate when estimated overall workload >= this.")
