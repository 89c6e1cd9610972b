"""The shared OPE tester: a small tabular MDP with exact values by dynamic programming.

Finite horizon H, fixed initial state, stochastic transitions with an absorbing terminal
state, deterministic rewards r(s, a). Observations are (s, t) so that the time-dependent
finite-horizon Q_t(s, a) is a function of the observation, and the estimators' horizon (the
logged steps, at most H) is exactly the DP's. Every estimator test samples datasets here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.estimators import get_estimator
from rlformulate.ope.targets import TabularPolicy


def state_of(observations: np.ndarray) -> np.ndarray:  # (N, 2) -> (N,)
    return observations[:, 0].astype(np.int64)


@dataclass(frozen=True)
class TabularMDP:
    transitions: np.ndarray  # (S, A, S + 1); column S is the absorbing terminal state
    rewards: np.ndarray  # (S, A) deterministic r(s, a)
    horizon: int
    gamma: float
    initial_state: int = 0

    @property
    def n_states(self) -> int:
        return self.rewards.shape[0]

    @property
    def n_actions(self) -> int:
        return self.rewards.shape[1]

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
