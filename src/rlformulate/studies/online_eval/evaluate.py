"""One participant session of the online study as plain functions (no Prefect).

A session is one episode of ``rlformulate/MATB-v0`` with the participant's operator
(``options={"participant": id}``: the operator's parameters are drawn from the id, as the
collector's are) and the session's blocks. The agent decides every 5 s:

- RB: ``rule_based_action`` on the observation;
- RL: the champion's greedy action on its own features, taken from the observation the way the
  state-space study took them from the logged table (``spaces.observe``; derived features get
  fresh noise, as in its ground-truth rollouts);
- RLFT: RL, and after every block but the last a CQL fine-tuning of its weights on the logged data
  plus the session's own transitions so far (``agents.finetune`` steps).

``SessionMetrics`` turns the session into the paper's metrics per condition; the session's entry
carries them as long-format rows (participant, agent, condition, metric, value).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from rlformulate.config.sections import CandidateConfig, DerivedFeatureConfig
from rlformulate.data.table import LoggedDataset
from rlformulate.files import write_atomic
from rlformulate.formulation.rewards import RewardFunction, build_reward
from rlformulate.formulation.spaces import (
    StateSpace,
    build_space,
    observe,
    offline_observations,
)
from rlformulate.policies.references import PolicyHandle, load_policy
from rlformulate.runs.child_runs import TrackingHandle, in_child_run
from rlformulate.studies.online_eval.config import FinetuneConfig, OnlineEvalConfig
from rlformulate.studies.online_eval.plan import block_schedule
from rlformulate.studies.online_eval.sessions import ParticipantSession
from rlformulate.tracking import NullRecorder
from rlformulate.training.epochs import TrainingDiverged
from rlformulate.version import __version__

LOG = logging.getLogger("rlformulate")


def policy_space(handle: PolicyHandle) -> StateSpace:
    """The RL policy's state space over the simulator's features: its base features, then its derived ones."""
    from rlformulate.envs.matb import FEATURES

    derived = [DerivedFeatureConfig(**spec) for spec in handle.derived]
    names = {d.name for d in derived}
    cand = CandidateConfig(name="rl", features=[f for f in handle.features if f not in names], derived=derived)
    return build_space(cand, {"all": list(FEATURES)}, 0)


class Agent:
    """What a session asks of an agent: an action per observation; RLFT also learns from what it sees."""

    def act(self, obs: np.ndarray) -> int:  # obs: (len(FEATURES),) the simulator's observation
        raise NotImplementedError

    def record(self, obs: np.ndarray, action: int, components: dict[str, float], next_obs: np.ndarray) -> None:
        """One decision of the session and its reward components (only RLFT keeps them)."""

    def after_block(self, block: int) -> dict | None:
        """Called after every block but the last (only RLFT does something: it fine-tunes)."""
        return None


class RuleBasedAgent(Agent):
    """The paper's RB agent."""

    def __init__(self, threshold: float, release: float):
        self.threshold, self.release = threshold, release

    def act(self, obs: np.ndarray) -> int:
        from rlformulate.envs.matb import rule_based_action

        return int(rule_based_action(obs, threshold=self.threshold, release=self.release))


class PolicyAgent(Agent):
    """The RL agent: the champion's greedy action on its features of the observation."""

    def __init__(self, handle: PolicyHandle, seed: int):
        from rlformulate.envs.matb import FEATURES

        self.handle, self.algo, self.space = handle, load_policy(handle, seed), policy_space(handle)
        self.features = list(FEATURES)
        self.rng = np.random.default_rng([int(seed), 0x0A11E])  # fresh noise for derived features

    def features_of(self, obs: np.ndarray) -> np.ndarray:
        """(1, dim) float32: the policy's view of one observation."""
        row = np.asarray(obs, dtype=np.float32).reshape(1, -1)
        return observe(self.space, {f: row[:, k] for k, f in enumerate(self.features)}, lambda d: self.rng)

    def act(self, obs: np.ndarray) -> int:
        return int(np.asarray(self.algo.predict(self.features_of(obs))).reshape(-1)[0])


class FinetunedAgent(PolicyAgent):
    """RLFT: the RL agent, fine-tuned with CQL after every block on the logged data plus the session so far."""

    def __init__(self, handle: PolicyHandle, seed: int, dataset: LoggedDataset, reward: RewardFunction,
                 finetune: FinetuneConfig, fit_seed: list[int]):
        super().__init__(handle, seed)
        self.cfg, self.fit_seed, self.reward = finetune, fit_seed, reward
        s = dataset.schema
        frame = dataset.frame
        self.logged = (offline_observations(self.space, frame, seed), frame[s.action].to_numpy(np.int64),
                       reward.relabel(dataset).astype(np.float32), frame[s.terminal].to_numpy(bool),
                       frame[s.truncated].to_numpy(bool))
        self.action_size = s.action_size
        self.obs: list[np.ndarray] = []
        self.actions: list[int] = []
        self.rewards: list[float] = []
        self.last_next: np.ndarray | None = None

    def record(self, obs, action, components, next_obs) -> None:
        self.obs.append(self.features_of(obs)[0])
        self.actions.append(int(action))
        self.rewards.append(float(self.reward.of_components(components)))
        self.last_next = self.features_of(next_obs)[0]

    def session_arrays(self):
        """The session so far as one episode ending in a timeout; its last row is the current observation
        (a timeout's last row is not a transition in d3rlpy), so every decision made is a transition."""
        n = len(self.actions)
        obs = np.vstack([np.stack(self.obs), self.last_next[None, :]]).astype(np.float32)
        actions = np.array(self.actions + [0], dtype=np.int64)
        rewards = np.array(self.rewards + [0.0], dtype=np.float32)
        timeouts = np.zeros(n + 1, dtype=bool)
        timeouts[-1] = True
        return obs, actions, rewards, np.zeros(n + 1, dtype=bool), timeouts

    def after_block(self, block: int) -> dict:
        parts = [self.logged] + [self.session_arrays()] * self.cfg.session_repeat
        obs, actions, rewards, terminals, timeouts = (np.concatenate([p[i] for p in parts]) for i in range(5))
        started = time.perf_counter()
        loss = finetune_cql(self.algo, obs, actions, rewards, terminals, timeouts, self.action_size, self.cfg,
                            [*self.fit_seed, block])
        out = {"block": block + 1, "loss": loss, "session_transitions": len(self.actions),
               "transitions": int(len(actions) - timeouts.sum()), "wall_time_s": round(time.perf_counter() - started, 2)}
        LOG.info("RLFT after block %d: CQL %d steps on %d transitions (%d of the session), loss %.4g", block + 1,
                 self.cfg.n_steps, out["transitions"], len(self.actions), loss)
        return out


def finetune_cql(algo, observations: np.ndarray, actions: np.ndarray, rewards: np.ndarray, terminals: np.ndarray,
                 timeouts: np.ndarray, action_size: int, cfg: FinetuneConfig, seed: list[int]) -> float:
    """Continue training a d3rlpy DiscreteCQL ``algo`` in place for ``cfg.n_steps``; the last epoch's mean loss.

    Arrays: observations (N, dim) float32, actions (N,), rewards (N,), terminals and timeouts (N,) bool.
    Raises TrainingDiverged on a non-finite loss.
    """
    import d3rlpy
    from d3rlpy.dataset import MDPDataset
    from d3rlpy.logging import NoopAdapterFactory

    d3rlpy.seed(int(np.random.default_rng(seed).integers(2**31)))
    data = MDPDataset(observations=observations.astype(np.float32), actions=actions.reshape(-1, 1),
                      rewards=rewards.astype(np.float32).reshape(-1, 1), terminals=terminals.astype(np.float32),
                      timeouts=timeouts.astype(np.float32), action_size=action_size)
    kwargs = dict(n_steps=cfg.n_steps, n_steps_per_epoch=cfg.n_steps_per_epoch, experiment_name="rlft",
                  with_timestamp=False, logger_adapter=NoopAdapterFactory(), show_progress=False,
                  save_interval=10**9)
    if cfg.trainer == "fast":
        from rlformulate.training.fast import fast_fitter

        epochs = fast_fitter(algo, data, **kwargs)
    else:
        epochs = algo.fitter(data, **kwargs)
    loss = math.nan
    for epoch, metrics in epochs:
        bad = {k: v for k, v in metrics.items() if not math.isfinite(v)}
        if bad:
            raise TrainingDiverged(f"RLFT fine-tuning diverged at epoch {epoch}: non-finite {bad}")
        loss = float(metrics.get("loss", math.nan))
    return loss


def make_agent(cfg: OnlineEvalConfig, s: ParticipantSession, dataset: LoggedDataset, policy: dict | None):
    if s.agent == "RB":
        return RuleBasedAgent(cfg.agents.rb.threshold, cfg.agents.rb.release)
    handle = PolicyHandle.from_dict(policy)
    if s.agent == "RL":
        return PolicyAgent(handle, cfg.seed)
    reward = build_reward(cfg.reward, dataset.schema.reward_components)
    return FinetunedAgent(handle, cfg.seed, dataset, reward, cfg.agents.finetune, [cfg.seed, s.participant])


def run_session(cfg: OnlineEvalConfig, s: ParticipantSession, dataset: LoggedDataset, policy: dict | None,
                work_dir: Path, recorder=None) -> dict:
    """One session in the simulator; its ``result.json`` entry with the metrics as long-format ``rows``."""
    from rlformulate.envs.matb import DECISION_S, make_env
    from rlformulate.envs.matb.metrics import SessionMetrics
    from rlformulate.envs.matb.operator import Participant

    rec = recorder or NullRecorder()
    started = time.perf_counter()
    traits = asdict(Participant.draw(s.participant))
    rec.params({"participant": s.participant, "agent": s.agent, "order": s.order, "scenario_seed": s.scenario_seed,
                "schedule": "-".join(cfg.session.schedule), "block_s": cfg.session.block_s, "seed": cfg.seed,
                "rlformulate.version": __version__, **{f"operator.{k}": v for k, v in traits.items() if k != "pid"},
                **({"rl": policy["reference"], "rl.fingerprint": policy["fingerprint"]} if s.agent != "RB" else {}),
                **({f"finetune.{k}": v for k, v in cfg.agents.finetune.model_dump().items()}
                   if s.agent == "RLFT" else {})})
    agent = make_agent(cfg, s, dataset, policy)
    reward = build_reward(cfg.reward, dataset.schema.reward_components)
    metrics = SessionMetrics(step_s=float(DECISION_S))
    blocks = block_schedule(cfg)
    env = make_env()
    log, finetunes = [], []
    try:
        obs, info = env.reset(seed=s.scenario_seed, options={
            "participant": s.participant, "schedule": list(cfg.session.schedule), "block_s": cfg.session.block_s})
        for b, block in enumerate(blocks):
            for step in range(block.start_step, block.end_step):
                action = agent.act(obs)
                next_obs, _, terminated, truncated, info = env.step(action)
                if info["condition"] != block.condition:  # the env's plan and ours must agree
                    raise RuntimeError(f"step {step}: the simulator is in {info['condition']}, the plan in "
                                       f"{block.condition}")
                metrics.add(info, action)
                agent.record(obs, action, info["reward_components"], next_obs)
                log.append({"step": step, "block": b + 1, "condition": block.condition, "action": action,
                            "reward": reward.of_components(info["reward_components"]),
                            "latent_workload": info["latent_workload"], "engaged_task": info["engaged_task"]})
                obs = next_obs
            if b + 1 < len(blocks):
                done = agent.after_block(b)
                if done:
                    finetunes.append(done)
                    rec.metrics({"rlft.loss": done["loss"]}, step=done["block"])
        if not truncated or terminated:
            raise RuntimeError("the session ended off the plan's last decision")
    finally:
        env.close()
    rows = [{"participant": s.participant, "agent": s.agent, **r} for r in metrics.rows()]
    rec.metrics({f"{r['metric']}.{r['condition']}": r["value"] for r in rows if math.isfinite(r["value"])})
    frame = pd.DataFrame(log)
    path = Path(work_dir) / "sessions" / f"{s.name}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, frame.to_csv(index=False))
    rec.artifact(str(path))
    ret = float(frame["reward"].sum())
    entry = {"name": s.name, "status": "finished", "reused": False, "mlflow_run_id": None, "error": None,
             "participant": s.participant, "agent": s.agent, "order": s.order, "scenario_seed": s.scenario_seed,
             "steps": len(frame), "return": ret, "actions": {str(a): int(n) for a, n in
                                                               frame["action"].value_counts().sort_index().items()},
             "finetune": finetunes, "rows": rows, "session_log": str(path),
             "wall_time_s": round(time.perf_counter() - started, 2)}
    rec.metrics({"return": ret, "wall_time_s": entry["wall_time_s"]})
    LOG.info("%s: %d decisions, return %.1f (%s), %.1f s", s.name, len(frame), ret, cfg.reward.name,
             entry["wall_time_s"])
    return entry


def evaluate_session(cfg: OnlineEvalConfig, s: ParticipantSession, dataset: LoggedDataset, policy: dict | None,
                     handle: TrackingHandle, work_dir: Path, key: str = "") -> dict:
    """``run_session`` inside its own MLflow child run ``<study>/<session>/<seed>``. Raises CandidateFailed."""
    return in_child_run(cfg, s.name, handle, key, lambda rec: run_session(cfg, s, dataset, policy, work_dir, rec))
