"""The one tabular-MDP harness: small MDPs whose exact values dynamic programming gives.

Two MDPs share the shape ``transitions`` (S, A, S + 1), column S the absorbing terminal state:

``TabularMDP``, the OPE tester: finite horizon H, fixed initial state, stochastic transitions,
deterministic rewards r(s, a). Observations are (s, t) so that the time-dependent finite-horizon
Q_t(s, a) is a function of the observation, and the estimators' horizon (the logged steps, at
most H) is exactly the DP's. Every estimator test samples datasets here.

``DiscountedMDP``, the coverage benchmark's MDP (bench/fqe_coverage.py, tests/ope/fqe/test_coverage.py):
stochastic transitions, Gaussian rewards around r(s, a), and initial states drawn from a known distribution d0. Its value is the
infinite-horizon discounted one, J(pi) = sum_s d0(s) V^pi(s) with V^pi = (I - gamma P_pi)^-1 r_pi,
the *population* estimand: a new dataset draws new initial states. Logged episodes are cut at
``horizon`` steps, long enough (every step ends the episode with probability >= 0.2) that the
cut almost never happens; a cut episode is marked ``truncated`` and FQE bootstraps past it.
Features are one-hot columns s0..s{S-1}.

``logged_dataset`` turns logged rows into a validated LoggedDataset (the chain of
tests/policies/test_wrappers.py and ``DiscountedMDP.log`` both use it); ``OneHotTablePolicy`` is a fake
d3rlpy algorithm that looks its action up in a table over one-hot state features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import LoggedDataset, fingerprint_frame, validate_frame
from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.estimators import get_estimator
from rlformulate.ope.targets import TabularPolicy


@dataclass(frozen=True)
class _Tabular:
    """What both MDPs share: S states, A actions, transitions with an absorbing terminal state."""

    transitions: np.ndarray  # (S, A, S + 1); column S is the absorbing terminal state

    @property
    def n_states(self) -> int:
        return self.transitions.shape[0]

    @property
    def n_actions(self) -> int:
        return self.transitions.shape[1]


def logged_dataset(rows: list[dict], features: list[str], action_size: int, name: str) -> LoggedDataset:
    """A validated LoggedDataset of ``rows`` (episode, step, features, action, r.task, terminal, truncated, behavior_prob)."""
    frame = pd.DataFrame(rows)
    schema = TableSchemaConfig(features={"state": features}, reward_components=["task"], action_size=action_size)
    validate_frame(frame, schema, name)
    return LoggedDataset(frame, schema, None, fingerprint_frame(frame, schema))


class OneHotTablePolicy:
    """A fake d3rlpy algorithm: action = table[argmax of the first len(table) one-hot features] (0 on all-zero rows)."""

    observation_scaler = None

    def __init__(self, table: np.ndarray):
        self.table = torch.as_tensor(np.asarray(table, dtype=np.int64))
        self.impl = self
        self.seen_dims = set()

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B,)
        self.seen_dims.add(x.shape[1])
        one_hot = x[:, :len(self.table)]
        return self.table[one_hot.argmax(dim=1)] * (one_hot.sum(dim=1) > 0)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.predict_best_action(torch.as_tensor(x)).numpy()


@dataclass(frozen=True)
class DiscountedMDP(_Tabular):
    reward_mean: np.ndarray  # (S, A) E[r | s, a]
    reward_sd: float  # r = reward_mean[s, a] + reward_sd * N(0, 1)
    initial: np.ndarray  # (S,) d0, the initial-state distribution
    gamma: float

    @property
    def features(self) -> list[str]:
        return [f"s{i}" for i in range(self.n_states)]

    def state_values(self, pi: np.ndarray) -> np.ndarray:  # (S, A) -> (S,)
        """V^pi(s) = E[sum_t gamma^t r_t | s_0 = s], solving the Bellman equation exactly."""
        p_pi = np.einsum("sa,sat->st", pi, self.transitions[:, :, :-1])  # (S, S), terminal dropped (V = 0)
        r_pi = np.sum(pi * self.reward_mean, axis=1)
        return np.linalg.solve(np.eye(self.n_states) - self.gamma * p_pi, r_pi)

    def value(self, pi: np.ndarray) -> float:
        """J(pi) = sum_s d0(s) V^pi(s): the population estimand over the initial-state distribution."""
        return float(self.initial @ self.state_values(pi))

    def log(self, mu: np.ndarray, n_episodes: int, seed: int, horizon: int = 50) -> LoggedDataset:
        """``n_episodes`` episodes of behaviour policy ``mu`` (S, A), with its propensities."""
        rng = np.random.default_rng(seed)
        rows = []
        for ep in range(n_episodes):
            s = int(rng.choice(self.n_states, p=self.initial))
            for t in range(horizon):
                a = int(rng.choice(self.n_actions, p=mu[s]))
                nxt = int(rng.choice(self.n_states + 1, p=self.transitions[s, a]))
                done = nxt == self.n_states
                rows.append({"episode": ep, "step": t, **{f: float(s == i) for i, f in enumerate(self.features)},
                             "action": a, "r.task": self.reward_mean[s, a] + self.reward_sd * rng.standard_normal(),
                             "terminal": done, "truncated": (t == horizon - 1) and not done,
                             "behavior_prob": float(mu[s, a])})
                if done:
                    break
                s = nxt
        return logged_dataset(rows, self.features, self.n_actions, "mdp")


def make_coverage_mdp() -> DiscountedMDP:
    """6 states, 3 actions, gamma = 0.9; each (s, a) ends the episode w.p. 0.2-0.35; reward sd 1; d0 on 4 states."""
    rng = np.random.default_rng(2027)
    n_states, n_actions = 6, 3
    p = rng.dirichlet(np.full(n_states, 0.7), size=(n_states, n_actions))  # (S, A, S)
    stop = rng.uniform(0.2, 0.35, size=(n_states, n_actions, 1))
    transitions = np.concatenate([(1 - stop) * p, stop], axis=2)
    reward_mean = np.round(rng.uniform(-1.0, 2.0, size=(n_states, n_actions)), 1)
    initial = np.array([0.4, 0.3, 0.2, 0.1, 0.0, 0.0])
    return DiscountedMDP(transitions, reward_mean, reward_sd=1.0, initial=initial, gamma=0.9)


# the coverage benchmark's behaviour policy (stochastic, every action at least 0.15) and target table
COVERAGE_MU = np.array([[0.5, 0.3, 0.2], [0.2, 0.5, 0.3], [0.3, 0.2, 0.5],
                        [0.4, 0.4, 0.2], [0.15, 0.35, 0.5], [1 / 3, 1 / 3, 1 / 3]])
COVERAGE_TABLE = np.array([1, 2, 0, 2, 1, 0])  # the evaluated deterministic policy, one action per state


def fqe_initial_values(data: LoggedDataset, table: np.ndarray, cfg, gamma: float, seed: int) -> np.ndarray:
    """V(s0) of each logged initial state under ``cfg.ensemble`` FQE fits of the table policy, (K, n0)."""
    from rlformulate.config.sections import CandidateConfig
    from rlformulate.formulation.spaces import (
        build_space,
        offline_observations,
        projection_indices,
    )
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.policies.wrappers import ProjectedPolicy

    features = data.schema.features["state"]
    space = build_space(CandidateConfig(name="S", features=features), data.schema.features, 0)
    obs = offline_observations(space, data.frame, seed=0)
    policy = ProjectedPolicy(OneHotTablePolicy(table), projection_indices(space, space))
    rewards = data.frame["r.task"].to_numpy()
    return fit_fqe_ensemble(policy, obs, data, rewards, cfg, gamma, seed, obs[data.initial_rows()])[2]


def coverage_runs(mdp: DiscountedMDP, mu: np.ndarray, table: np.ndarray, cfg, ensembles: list[int], n_datasets: int,
                  n_episodes: int, confidence: float, seed: int = 1000, on_dataset=None) -> dict[int, dict]:
    """FQE intervals of the table policy's value on ``n_datasets`` fresh datasets, for each ensemble size.

    Returns, per K: ``value``, ``low``, ``high`` (``bootstrap_ensemble_mean`` of the K fits' V(s0)) and
    ``logged_truth`` (the DP value averaged over that dataset's logged initial states), each (n_datasets,),
    and ``fits``, the list of each dataset's (K, n0) V(s0).
    Dataset d is logged with seed ``seed + d``; its fits use seed d (fit k of an ensemble: d + k).
    """
    from rlformulate.ope.bootstrap import bootstrap_ensemble_mean

    v_true = mdp.state_values(np.eye(mdp.n_actions)[table])
    out = {k: {key: [] for key in ("value", "low", "high", "logged_truth", "fits")} for k in ensembles}
    for d in range(n_datasets):
        data = mdp.log(mu, n_episodes, seed=seed + d)
        s0 = data.frame.loc[data.initial_rows(), mdp.features].to_numpy().argmax(axis=1)
        for k in ensembles:
            fits = fqe_initial_values(data, table, cfg.model_copy(update={"ensemble": k}), mdp.gamma, d)
            est = bootstrap_ensemble_mean(fits, 2000, confidence, seed=d)
            for key, x in (("value", est.value), ("low", est.ci_low), ("high", est.ci_high),
                           ("logged_truth", v_true[s0].mean()), ("fits", fits)):
                out[k][key].append(x)
        if on_dataset is not None:
            on_dataset(d)
    return {k: {key: x if key == "fits" else np.array(x) for key, x in r.items()} for k, r in out.items()}


# ---- the finite-horizon OPE tester ------------------------------------------------------------


def state_of(observations: np.ndarray) -> np.ndarray:  # (N, 2) -> (N,)
    return observations[:, 0].astype(np.int64)


@dataclass(frozen=True)
class TabularMDP(_Tabular):
    rewards: np.ndarray  # (S, A) deterministic r(s, a)
    horizon: int
    gamma: float
    initial_state: int = 0

    def policy(self, probs: np.ndarray) -> TabularPolicy:
        return TabularPolicy(probs, state_of)

    def q_values(self, pi: np.ndarray) -> np.ndarray:  # (S, A) -> (H, S, A)
        """Finite-horizon Q^pi_t by backward induction; V_H = 0 and V(terminal) = 0."""
        q = np.zeros((self.horizon, self.n_states, self.n_actions))
        v_next = np.zeros(self.n_states)
        for t in reversed(range(self.horizon)):
            q[t] = self.rewards + self.gamma * self.transitions[:, :, :-1] @ v_next
            v_next = np.sum(pi * q[t], axis=1)
        return q

    def value(self, pi: np.ndarray) -> float:
        """J(pi) = V^pi_0(s_0) = E[sum_{t<H} gamma^t r_t]."""
        return float(np.sum(pi[self.initial_state] * self.q_values(pi)[0, self.initial_state]))

    def deterministic(self) -> TabularMDP:
        """The same MDP with each (s, a) moving to its most likely next state."""
        p = np.zeros_like(self.transitions)
        idx = self.transitions.argmax(axis=2)
        np.put_along_axis(p, idx[..., None], 1.0, axis=2)
        return TabularMDP(p, self.rewards, self.horizon, self.gamma, self.initial_state)

    def sample(self, mu: np.ndarray, n_episodes: int, rng: np.random.Generator) -> EpisodeBatch:
        """``n_episodes`` episodes of behaviour policy ``mu`` (S, A), all simulated at once."""
        s = np.full(n_episodes, self.initial_state)
        alive = np.ones(n_episodes, dtype=bool)
        cols = {k: [] for k in ("episode", "t", "s", "a", "r", "mu", "terminal")}
        for t in range(self.horizon):
            ep = np.flatnonzero(alive)
            if ep.size == 0:
                break
            st = s[ep]
            a = (rng.random(ep.size)[:, None] > np.cumsum(mu[st], axis=1)).sum(axis=1)
            nxt = (rng.random(ep.size)[:, None] > np.cumsum(self.transitions[st, a], axis=1)).sum(axis=1)
            nxt = np.minimum(nxt, self.n_states)  # guard against cumsum rounding below 1
            ended = nxt == self.n_states
            for k, v in (("episode", ep), ("t", np.full(ep.size, t)), ("s", st), ("a", a),
                         ("r", self.rewards[st, a]), ("mu", mu[st, a]), ("terminal", ended)):
                cols[k].append(v)
            s[ep] = np.where(ended, 0, nxt)
            alive[ep[ended]] = False
        c = {k: np.concatenate(v) for k, v in cols.items()}
        order = np.lexsort((c["t"], c["episode"]))
        c = {k: v[order] for k, v in c.items()}
        return EpisodeBatch.from_arrays(
            observations=np.stack([c["s"], c["t"]], axis=1),
            actions=c["a"], rewards=c["r"], behavior_probs=c["mu"], terminals=c["terminal"],
            episode_ids=c["episode"], action_size=self.n_actions,
        )

    def datasets(self, mu: np.ndarray, n_datasets: int, n_episodes: int, seed: int) -> list[EpisodeBatch]:
        """``n_datasets`` independent datasets of ``n_episodes`` episodes each."""
        big = self.sample(mu, n_datasets * n_episodes, np.random.default_rng(seed))
        return [big.subset(np.arange(i * n_episodes, (i + 1) * n_episodes)) for i in range(n_datasets)]


class TabularQModel:
    """q_values(obs (N, 2)) = q[t, s, :] from a (H, S, A) table."""

    def __init__(self, q: np.ndarray):
        self.q = q

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        return self.q[observations[:, 1].astype(np.int64), state_of(observations)]


def make_mdp() -> TabularMDP:
    """4 states, 2 actions, H = 6, gamma = 0.9; every (s, a) ends the episode w.p. 0.05-0.15."""
    rng = np.random.default_rng(12345)
    p = rng.dirichlet(np.ones(4), size=(4, 2))  # (S, A, S)
    stop = rng.uniform(0.05, 0.15, size=(4, 2, 1))
    transitions = np.concatenate([(1 - stop) * p, stop], axis=2)
    rewards = np.array([[0.0, 1.0], [-0.5, 2.0], [1.5, 0.0], [2.0, -1.0]])
    return TabularMDP(transitions, rewards, horizon=6, gamma=0.9)


# behaviour and target policies, both stochastic, different in every state
MU = np.array([[0.5, 0.5], [0.6, 0.4], [0.4, 0.6], [0.5, 0.5]])
PI = np.array([[0.3, 0.7], [0.3, 0.7], [0.6, 0.4], [0.8, 0.2]])


def estimates(name: str, batches: list[EpisodeBatch], mdp: TabularMDP, pi: np.ndarray,
              q_model=None, **params) -> np.ndarray:
    """The named estimator's value on each dataset, (n_datasets,)."""
    est, policy = get_estimator(name, **params), mdp.policy(pi)
    return np.array([est.estimate(b, policy, mdp.gamma, q_model).value for b in batches])


def reference_estimate(name: str, batch: EpisodeBatch, pi_probs, gamma: float, q_model=None) -> float:
    """Naive loop-over-episodes-and-steps implementation of each estimator, for cross-checks.

    ``pi_probs(obs) -> (N, A)``. Ended episodes keep their final weight in the per-step
    normalisers of WPDIS and WDR (absorbing-state padding).
    """
    eps = []
    for e in range(batch.n_episodes):
        rows = slice(batch.episode_starts[e], batch.episode_starts[e + 1])
        obs, a = batch.observations[rows], batch.actions[rows]
        p = pi_probs(obs)
        rho = p[np.arange(len(a)), a] / batch.behavior_probs[rows]
        q = q_model.q_values(obs) if q_model is not None else np.zeros_like(p)
        eps.append({"r": batch.rewards[rows], "w": np.cumprod(rho), "q": q[np.arange(len(a)), a],
                    "v": (p * q).sum(axis=1)})
    n, horizon = len(eps), max(len(x["r"]) for x in eps)

    def w_at(x, t):  # w_t, held after the end; w_{-1} = 1
        return 1.0 if t < 0 else x["w"][min(t, len(x["w"]) - 1)]

    total = 0.0
    if name == "dm":
        return float(np.mean([x["v"][0] for x in eps]))
    if name in ("is", "wis"):
        W = np.array([x["w"][-1] for x in eps])
        G = np.array([sum(gamma**t * r for t, r in enumerate(x["r"])) for x in eps])
        return float(np.mean(W * G) if name == "is" else np.sum(W * G) / np.sum(W))
    for t in range(horizon):
        live = [x for x in eps if t < len(x["r"])]
        if name == "pdis":
            total += gamma**t * sum(x["w"][t] * x["r"][t] for x in live) / n
        elif name == "wpdis":
            total += gamma**t * sum(x["w"][t] * x["r"][t] for x in live) / sum(w_at(x, t) for x in eps)
        elif name == "dr":
            total += gamma**t * sum(x["w"][t] * (x["r"][t] - x["q"][t]) + w_at(x, t - 1) * x["v"][t]
                                    for x in live) / n
        elif name == "wdr":
            total += gamma**t * (sum(x["w"][t] * (x["r"][t] - x["q"][t]) for x in live)
                                 / sum(w_at(x, t) for x in eps)
                                 + sum(w_at(x, t - 1) * x["v"][t] for x in live)
                                 / sum(w_at(x, t - 1) for x in eps))
        else:
            raise KeyError(name)
    return float(total)
