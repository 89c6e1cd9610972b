"""The pessimistic target of the batched FQE ensemble (``ope.fqe.pessimism``, rlformulate.ope.fqe.batched).

With beta > 0 every member regresses on y = r + gamma (1 - terminal) (mean_j V_j(s') - beta std_j V_j(s')),
the mean and population std over the K target networks, all evaluated on the member's own s'. Known
answers: two members whose target networks are set to constant Q-values (net 1: Q(., a) = (1, 5),
net 2: (3, 1)) on a two-step chain s0 --(r 0)--> s1 --(r 1, terminal)-->. For the greedy policy
pi(s') = 1: V = (5, 1), mean 3, std 2. For pi(. | s') = (0.25, 0.75): V = (4, 1.5), mean 2.75, std
1.25 (the spread of the members' expected values, not the expectation of per-action spreads, which
would give 1.0 at beta 1). beta = 0 is today's step, bit for bit; a config asking for it without a
batched ensemble is refused, naming ``ope.fqe.pessimism``.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

from rlformulate.config.sections import CandidateConfig, FQEConfig
from rlformulate.formulation.spaces import (
    build_space,
    offline_observations,
    projection_indices,
)
from rlformulate.policies.wrappers import ProjectedPolicy
from tests.mdp import COVERAGE_TABLE, OneHotTablePolicy, logged_dataset

GAMMA = 0.9
CFG = FQEConfig(n_steps=60, n_steps_per_epoch=30, learning_rate=1e-2, batch_size=4, target_update_interval=7,
                hidden_units=[8], ensemble=2, loss="squared", compile=False)
TARGET_Q = ((1.0, 5.0), (3.0, 1.0))  # net j's constant Q_target_j(., a)


class SoftTablePolicy:
    """pi(. | s) = probs[s] over one-hot state features (a stochastic target policy)."""

    observation_scaler = None

    def __init__(self, probs):
        self.probs = torch.as_tensor(np.asarray(probs, dtype=np.float32))
        self.impl = self

    def target_action_probs(self, x: torch.Tensor) -> torch.Tensor:
        return self.probs[x[:, :len(self.probs)].argmax(dim=1)]

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.probs[torch.as_tensor(x)[:, :len(self.probs)].argmax(dim=1)].argmax(dim=1).numpy()


def _chain(n_episodes=3):
    rows = []
    for ep in range(n_episodes):
        rows.append({"episode": ep, "step": 0, "s0": 1.0, "s1": 0.0, "action": 0, "r.task": 0.0,
                     "terminal": False, "truncated": False, "behavior_prob": 1.0})
        rows.append({"episode": ep, "step": 1, "s0": 0.0, "s1": 1.0, "action": 0, "r.task": 1.0,
                     "terminal": True, "truncated": False, "behavior_prob": 1.0})
    return logged_dataset(rows, ["s0", "s1"], 2, "chain")


def _model(policy_kind: str, pessimism: float, cfg=CFG):
    """A two-member BatchedFQE on the chain for a greedy (pi = 1) or stochastic (0.25, 0.75) policy."""
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.ope.fqe.batched import BatchedFQE, _Member
    from rlformulate.ope.fqe.build import make_fqe

    torch.set_num_threads(1)
    data = _chain()
    space = build_space(CandidateConfig(name="S", features=["s0", "s1"]), data.schema.features, 0)
    obs = offline_observations(space, data.frame, seed=0)
    if policy_kind == "greedy":
        policy = ProjectedPolicy(OneHotTablePolicy(np.array([1, 1])), projection_indices(space, space))
    else:
        policy = SoftTablePolicy([[0.25, 0.75], [0.25, 0.75]])
    members = [_Member(make_fqe(policy, cfg, GAMMA), to_mdp_dataset(obs, data, data.frame["r.task"].to_numpy()), s)
               for s in (0, 1)]
    return BatchedFQE(members, GAMMA, cfg.learning_rate, cfg.target_update_interval, loss=cfg.loss,
                      pessimism=pessimism)


def _set_constant(stacked: dict, q_per_member) -> None:
    """Every weight 0 and the last bias = member k's constant Q-values: Q_k(s, a) = q_per_member[k][a]."""
    with torch.no_grad():
        for p in stacked.values():
            p.zero_()
        stacked["q._fc.bias"].copy_(torch.as_tensor(q_per_member, dtype=torch.float32))


def _transitions(model, indices):
    """(reward, terminal) of each member's sampled rows, read from the model's own table, (K, B) each."""
    flat = (indices + model.offsets).reshape(-1)
    rows = model.table.index_select(0, flat)
    s = model.slices
    k, b = indices.shape
    return rows[:, s[4]].reshape(k, b).double(), rows[:, s[5]].reshape(k, b).double()


INDICES = torch.tensor([[0, 1, 2, 3], [1, 1, 0, 5]])  # member k's own rows (6 transitions each)


@pytest.mark.parametrize(("kind", "mean", "std"), [("greedy", 3.0, 2.0), ("stochastic", 2.75, 1.25)])
@pytest.mark.parametrize("beta", [0.5, 1.0, 2.0])
def test_the_target_is_mean_minus_beta_std_of_the_target_networks(kind, mean, std, beta):
    model = _model(kind, beta)
    _set_constant(model.target, TARGET_Q)
    _, _, y = model.regression_targets(INDICES)
    r, t = _transitions(model, INDICES)
    assert 0 < t.sum() < t.numel()  # both kinds of rows are in the batch
    expected = r + GAMMA * (1 - t) * (mean - beta * std)  # the same for both members: they share the ensemble
    np.testing.assert_allclose(y.squeeze(2).double().numpy(), expected.numpy(), rtol=1e-6, atol=1e-6)


def test_without_pessimism_each_member_bootstraps_from_its_own_target_network():
    model = _model("greedy", 0.0)
    _set_constant(model.target, TARGET_Q)
    _, _, y = model.regression_targets(INDICES)
    r, t = _transitions(model, INDICES)
    own = torch.tensor([[5.0], [1.0]], dtype=torch.float64)  # V_k(s') of member k's own network
    np.testing.assert_allclose(y.squeeze(2).double().numpy(), (r + GAMMA * (1 - t) * own).numpy(), atol=1e-6)


def test_the_step_regresses_on_that_target():
    """With the online networks constant too (Q = 0.5 everywhere), each member's squared loss is mean 0.5 (y - 0.5)^2."""
    model = _model("greedy", 1.0)
    _set_constant(model.target, TARGET_Q)
    _set_constant(model.params, ((0.5, 0.5), (0.5, 0.5)))
    r, t = _transitions(model, INDICES)
    y = r + GAMMA * (1 - t) * (3.0 - 1.0 * 2.0)
    losses = model.step(INDICES)
    np.testing.assert_allclose(losses.double().numpy(), (0.5 * (y - 0.5) ** 2).mean(dim=1).numpy(), rtol=1e-6)


def test_every_target_network_is_evaluated_on_every_members_own_next_states():
    """next_values[j, k] is d3rlpy's target network j on member k's s' (random initial weights, members differ)."""
    model = _model("greedy", 1.0)
    indices = torch.tensor([[0, 2, 4, 1], [3, 5, 1, 1]])
    flat = (indices + model.offsets).reshape(-1)
    rows = model.table.index_select(0, flat)
    next_obs = rows[:, model.slices[1]].reshape(2, 4, -1)
    served = model.next_target.index_select(0, flat)
    got = model.next_values(next_obs, served)
    actions = served.reshape(2, 4, 1)  # pi(s') = 1; 0 on a terminal row's all-zero s'
    assert set(actions.unique().tolist()) == {0, 1}
    model.write_back()
    for j, m in enumerate(model.members):
        with torch.no_grad():
            for k in range(2):
                q = m.fqe.impl.modules.targ_q_funcs[0](next_obs[k]).q_value.gather(1, actions[k]).squeeze(1)
                np.testing.assert_allclose(got[j, k].numpy(), q.numpy(), rtol=1e-5, atol=1e-6)
    assert (got[0] - got[1]).abs().max() > 1e-3  # the two networks differ, so the check means something


def test_beta_zero_is_todays_fit_bit_for_bit_and_beta_lowers_the_values():
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from tests.ope.fqe.test_batched import CFG as BATCHED_CFG
    from tests.ope.fqe.test_batched import _setup

    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    rewards, init = data.frame["r.task"].to_numpy(), obs[data.initial_rows()]

    def fit(**update):
        return fit_fqe_ensemble(policy, obs, data, rewards, BATCHED_CFG.model_copy(update=update), mdp.gamma, 11,
                                init)

    _, curve_default, default = fit()
    _, curve_zero, zero = fit(pessimism=0.0)
    assert np.array_equal(default, zero) and curve_default == curve_zero
    means = [fit(pessimism=beta)[2].mean() for beta in (1.0, 3.0)]
    assert default.mean() > means[0] > means[1]  # the backup is lowered where the members disagree


def test_pessimism_without_a_batched_ensemble_is_refused_naming_the_field():
    from rlformulate import load_config
    from rlformulate.config import ConfigError
    from rlformulate.ope.fqe.batched import BatchedFQE

    quick = Path(__file__).resolve().parents[3] / "configs/lunarlander/state_space.quick.yaml"
    for bad in (["ope.fqe.pessimism=1"], ["ope.fqe.pessimism=1", "ope.fqe.ensemble=3", "ope.fqe.ensemble_mode=sequential"]):
        with pytest.raises(ConfigError, match=r"ope\.fqe\.pessimism: pessimism 1 > 0 needs ensemble >= 2"):
            load_config(quick, bad)
    with pytest.raises(ConfigError, match=r"ope\.fqe\.pessimism: Input should be greater than or equal to 0"):
        load_config(quick, ["ope.fqe.pessimism=-0.5", "ope.fqe.ensemble=3"])
    assert load_config(quick, ["ope.fqe.pessimism=0.5", "ope.fqe.ensemble=2"]).ope.fqe.pessimism == 0.5
    assert FQEConfig(pessimism=0.5, ensemble=2).pessimism == 0.5
    with pytest.raises(ValueError, match="at least 2 members"):
        BatchedFQE(_model("greedy", 0.0).members[:1], GAMMA, 1e-3, 10, pessimism=1.0)
