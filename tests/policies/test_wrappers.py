"""The union-space FQE path against an exact answer: a tabular MDP solved by dynamic programming."""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import CandidateConfig, FQEConfig
from rlformulate.data.table import LoggedDataset, to_mdp_dataset
from rlformulate.formulation.spaces import (
    build_space,
    offline_observations,
    projection_indices,
    union_space,
)
from rlformulate.ope.fqe.fit import fit_fqe, initial_state_values
from rlformulate.policies.wrappers import ProjectedPolicy
from tests.mdp import OneHotTablePolicy, logged_dataset

GAMMA = 0.9
N_STATES = 4  # chain s0 -> s1 -> s2 -> s3 (terminal); action 1 moves right, action 0 stays
STAY_REWARD, GOAL_REWARD = 0.5, 1.0
TABLE = np.array([1, 0, 1])  # the evaluated policy: move, stay (forever), move


def step(s, a):
    if a == 0:
        return s, STAY_REWARD, False
    return s + 1, (GOAL_REWARD if s + 1 == N_STATES - 1 else 0.0), s + 1 == N_STATES - 1


def dp_value(s0=0):
    """Policy evaluation by iterating the Bellman equation to convergence."""
    v = np.zeros(N_STATES)
    for _ in range(2000):
        for s in range(N_STATES - 1):
            s2, r, done = step(s, TABLE[s])
            v[s] = r + (0.0 if done else GAMMA * v[s2])
    return v[s0]


class TablePolicy(OneHotTablePolicy):
    """A fake d3rlpy algorithm: the chain's lookup table over its one-hot state features."""

    def __init__(self):
        super().__init__(TABLE)


def logged_chain(n_episodes=300, horizon=12, seed=0) -> LoggedDataset:
    rng = np.random.default_rng(seed)
    rows = []
    for ep in range(n_episodes):
        s = 0
        for t in range(horizon):
            a = int(rng.integers(2))
            s2, r, done = step(s, a)
            rows.append({"episode": ep, "step": t, **{f"s{i}": float(s == i) for i in range(3)}, "action": a,
                         "r.task": r, "terminal": done, "truncated": (t == horizon - 1) and not done,
                         "behavior_prob": 0.5})
            s = s2
            if done:
                break
    return logged_dataset(rows, ["s0", "s1", "s2"], 2, "chain")


def test_projected_policy_routes_union_observations():
    policy = TablePolicy()
    wrapped = ProjectedPolicy(policy, np.array([3, 1, 0]))
    union = np.array([[0, 0, 0, 1, 9.0], [0, 1, 0, 0, 9.0]], dtype=np.float32)  # columns: junk, s1, junk, s0, noise
    np.testing.assert_array_equal(wrapped.predict(union), [1, 0])
    np.testing.assert_array_equal(wrapped.impl.predict_best_action(torch.as_tensor(union)).numpy(), [1, 0])


def test_fqe_on_union_space_matches_dynamic_programming():
    dataset = logged_chain()
    noise = {"name": "n0", "transform": "gaussian_noise"}
    cand = build_space(CandidateConfig(name="S", features=["s0", "s1", "s2"]), dataset.schema.features, 0)
    other = build_space(CandidateConfig(name="S_noise", features=["s2"], derived=[noise]), dataset.schema.features, 1)
    union = union_space([other, cand], dataset.feature_names)
    assert union.columns == ["s0", "s1", "s2", "n0"]
    policy = TablePolicy()
    wrapped = ProjectedPolicy(policy, projection_indices(cand, union))
    obs = offline_observations(union, dataset.frame, seed=0)
    rewards = dataset.frame["r.task"].to_numpy()
    cfg = FQEConfig(n_steps=4000, n_steps_per_epoch=2000, learning_rate=1e-3, batch_size=64,
                    target_update_interval=100, hidden_units=[64, 64])
    init = obs[dataset.initial_rows()]
    fqe, curve = fit_fqe(wrapped, to_mdp_dataset(obs, dataset, rewards), cfg, GAMMA, seed=0, initial_observations=init)
    estimate = initial_state_values(fqe, init).mean()
    truth = dp_value()
    assert truth == pytest.approx(4.5)  # 0 + 0.9 * 0.5 / (1 - 0.9)
    assert estimate == pytest.approx(truth, rel=0.08)
    assert policy.seen_dims == {3}  # the policy only ever saw its own 3 features
    assert len(curve) == 2


def test_random_policy_is_uniform_for_fqe_and_rollouts():
    from rlformulate.policies.wrappers import RandomPolicy

    p = RandomPolicy(5, seed=0)
    a = p.impl.predict_best_action(torch.zeros(50000, 0))
    counts = np.bincount(a.numpy(), minlength=5) / 50000
    np.testing.assert_allclose(counts, 0.2, atol=0.01)
    assert p.predict(np.zeros((7, 0))).shape == (7,)
    wrapped = ProjectedPolicy(p, np.array([], dtype=np.int64))
    assert wrapped.predict(np.zeros((3, 4), np.float32)).shape == (3,)


def test_epsilon_soft_policy_rollouts_have_the_dynamic_programming_value_of_the_epsilon_soft_target():
    """The IS family's truth: rollouts of EpsilonSoftPolicy on a tabular MDP equal DP's V(pi_eps)."""
    from rlformulate.policies.wrappers import EpsilonSoftPolicy
    from tests.mdp import make_mdp

    mdp, eps, n = make_mdp(), 0.3, 40_000
    greedy = np.array([1, 1, 0, 0])  # a deterministic policy of the states

    class Greedy:
        def predict(self, x):
            return greedy[x[:, 0].astype(np.int64)]

    soft = EpsilonSoftPolicy(Greedy(), mdp.n_actions, eps, seed=1)
    pi_eps = eps / mdp.n_actions + (1 - eps) * np.eye(mdp.n_actions)[greedy]  # (S, A)
    rng = np.random.default_rng(2)
    s = np.full(n, mdp.initial_state)
    alive, ret = np.ones(n, bool), np.zeros(n)
    for t in range(mdp.horizon):
        a = soft.predict(np.stack([s, np.full(n, t)], axis=1).astype(np.float32))
        ret += np.where(alive, mdp.gamma ** t * mdp.rewards[s, a], 0.0)
        cum = np.cumsum(mdp.transitions[s, a], axis=1)
        nxt = (rng.random(n)[:, None] > cum).sum(axis=1)
        alive &= nxt < mdp.n_states
        s = np.minimum(nxt, mdp.n_states - 1)
    se = ret.std() / n ** 0.5
    assert abs(ret.mean() - mdp.value(pi_eps)) < 4 * se
    assert abs(mdp.value(pi_eps) - mdp.value(np.eye(mdp.n_actions)[greedy])) > 10 * se  # the two truths differ
    freq = np.mean(soft.predict(np.zeros((n, 2), np.float32)) == greedy[0])
    assert freq == pytest.approx(1 - eps + eps / mdp.n_actions, abs=0.01)


def _uniform_dp_value(s0=0):
    """V of the uniform random policy on the chain, by iterating its Bellman equation."""
    v = np.zeros(N_STATES)
    for _ in range(2000):
        for s in range(N_STATES - 1):
            total = 0.0
            for a in (0, 1):
                s2, r, done = step(s, a)
                total += 0.5 * (r + (0.0 if done else GAMMA * v[s2]))
            v[s] = total
    return v[s0]


def test_expected_value_fqe_of_a_stochastic_policy_matches_dynamic_programming():
    from rlformulate.ope.fqe.expected import ExpectedDiscreteFQEImpl
    from rlformulate.policies.wrappers import RandomPolicy

    dataset = logged_chain()
    cand = build_space(CandidateConfig(name="S", features=["s0", "s1", "s2"]), dataset.schema.features, 0)
    obs = offline_observations(cand, dataset.frame, seed=0)
    wrapped = ProjectedPolicy(RandomPolicy(2, seed=0), projection_indices(cand, cand))
    cfg = FQEConfig(n_steps=4000, n_steps_per_epoch=2000, learning_rate=1e-3, batch_size=64,
                    target_update_interval=100, hidden_units=[64, 64])
    init = obs[dataset.initial_rows()]
    fqe, curve = fit_fqe(wrapped, to_mdp_dataset(obs, dataset, dataset.frame["r.task"].to_numpy()), cfg, GAMMA,
                         seed=0, initial_observations=init)
    assert isinstance(fqe.impl, ExpectedDiscreteFQEImpl)
    truth = _uniform_dp_value()
    assert truth == pytest.approx(1.739294, abs=1e-5)  # the linear system of the three Bellman equations
    values = initial_state_values(fqe, init, wrapped)
    assert values.mean() == pytest.approx(truth, rel=0.08) and np.ptp(values) < 1e-6  # the same s0: one value
    assert curve[-1] == pytest.approx(values.mean())

    # with one-hot probabilities the expected target is d3rlpy's own target of those actions, exactly
    from d3rlpy.torch_utility import TorchMiniBatch

    x = torch.as_tensor(obs[:64])
    batch = TorchMiniBatch(observations=x, actions=torch.zeros(64, 1), rewards=torch.zeros(64, 1), next_observations=x,
                           next_actions=torch.zeros(64, 1), returns_to_go=torch.zeros(64, 1),
                           terminals=torch.zeros(64, 1), intervals=torch.ones(64, 1), device="cpu:0")
    actions = torch.randint(2, (64,))
    expected = fqe.impl.compute_target(batch, torch.nn.functional.one_hot(actions, 2).float())
    torch.testing.assert_close(expected, super(ExpectedDiscreteFQEImpl, fqe.impl).compute_target(batch, actions))


def test_expected_value_fqe_of_an_epsilon_soft_target_matches_dynamic_programming():
    """DR and WDR's Q: FQE of pi_eps with the expected target equals DP's V(pi_eps), not the greedy value."""
    from rlformulate.policies.wrappers import EpsilonSoftPolicy
    from tests.mdp import (
        COVERAGE_MU,
        COVERAGE_TABLE,
        OneHotTablePolicy,
        make_coverage_mdp,
    )

    mdp, eps = make_coverage_mdp(), 0.5
    greedy_pi = np.eye(mdp.n_actions)[COVERAGE_TABLE]
    soft_pi = eps / mdp.n_actions + (1 - eps) * greedy_pi
    data = mdp.log(COVERAGE_MU, n_episodes=3000, seed=7)
    cand = build_space(CandidateConfig(name="S", features=mdp.features), data.schema.features, 0)
    obs = offline_observations(cand, data.frame, seed=0)
    init = obs[data.initial_rows()]
    s0 = init.argmax(axis=1)
    truth_soft, truth_greedy = mdp.state_values(soft_pi)[s0].mean(), mdp.state_values(greedy_pi)[s0].mean()
    assert abs(truth_soft - truth_greedy) > 0.3  # the two targets differ by far more than the tolerance below
    soft = EpsilonSoftPolicy(ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(cand, cand)),
                             mdp.n_actions, eps)
    probs = soft.target_action_probs(torch.as_tensor(init[:3]))
    np.testing.assert_allclose(probs.numpy(), soft_pi[s0[:3]], rtol=1e-6)
    cfg = FQEConfig(n_steps=3000, n_steps_per_epoch=1000, learning_rate=1e-3, batch_size=128,
                    target_update_interval=100, hidden_units=[64, 64])
    fqe, _ = fit_fqe(soft, to_mdp_dataset(obs, data, data.frame["r.task"].to_numpy()), cfg, mdp.gamma, seed=0,
                     initial_observations=init)
    estimate = initial_state_values(fqe, init, soft).mean()
    assert estimate == pytest.approx(truth_soft, abs=0.1), (estimate, truth_soft, truth_greedy)
