"""Randomized prior functions in the batched FQE ensemble (``ope.fqe.prior_scale``, rlformulate.ope.fqe.prior).

Member k's Q is f_k + beta * p_k, with p_k a fixed random network of the Q-network's shape. Known answers:
with every online and target weight 0 and the last biases set (f_k = b_k, the target c_k), the step's Q is
b_k[a] + beta p_k(s, a) and its target r + gamma (1 - terminal) (c_k[pi(s')] + beta p_k(s', pi(s'))), p_k
evaluated on its own; the fitted d3rlpy members predict the batched model's f + beta p exactly; beta = 0
is today's fit bit for bit. And what the prior is for, on the two-step chain s0 --(a 0, r 0)--> s1 --(a 0,
r 1, terminal)-->, where only action 0 is ever logged: the policy that takes it is valued at its DP value
gamma = 0.9 by every member, with or without the prior, while for the policy that takes the unlogged
action 1 the members' V(s0) spread apart by the prior's scale.
"""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import FQEConfig
from tests.ope.fqe.test_pessimism import GAMMA, INDICES, TARGET_Q, _chain, _set_constant, _transitions

CFG = FQEConfig(n_steps=60, n_steps_per_epoch=30, learning_rate=1e-2, batch_size=4, target_update_interval=7,
                hidden_units=[8], ensemble=2, loss="squared", compile=False)


def _model(scale: float, table=(1, 1), cfg=CFG):
    """A two-member BatchedFQE on the chain for the greedy policy pi(s) = table[s], priors from seeds 0 and 1."""
    from rlformulate.config.sections import CandidateConfig
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.formulation.spaces import build_space, offline_observations, projection_indices
    from rlformulate.ope.fqe.batched import BatchedFQE, _Member
    from rlformulate.ope.fqe.build import make_fqe
    from rlformulate.policies.wrappers import ProjectedPolicy
    from tests.mdp import OneHotTablePolicy

    torch.set_num_threads(1)
    data = _chain()
    space = build_space(CandidateConfig(name="S", features=["s0", "s1"]), data.schema.features, 0)
    obs = offline_observations(space, data.frame, seed=0)
    policy = ProjectedPolicy(OneHotTablePolicy(np.array(table)), projection_indices(space, space))
    members = [_Member(make_fqe(policy, cfg, GAMMA), to_mdp_dataset(obs, data, data.frame["r.task"].to_numpy()), s)
               for s in (0, 1)]
    return BatchedFQE(members, GAMMA, cfg.learning_rate, cfg.target_update_interval, loss=cfg.loss,
                      prior_scale=scale, prior_seeds=[0, 1])


def _own_priors(model):
    """p_k built again from member k's Q-network and its seed, independently of the model's own copies."""
    from rlformulate.ope.fqe.batched import _QValues
    from rlformulate.ope.fqe.prior import prior_network

    return [prior_network(_QValues(m.fqe.impl.modules.q_funcs[0]), s) for m, s in zip(model.members, (0, 1))]


def _rows(model, indices, column):
    flat = (indices + model.offsets).reshape(-1)
    k, b = indices.shape
    return model.table.index_select(0, flat)[:, model.slices[column]].reshape(k, b, -1)


@pytest.mark.parametrize("beta", [0.5, 3.0])
def test_the_step_and_its_target_add_beta_times_each_members_own_prior(beta):
    model = _model(beta)
    _set_constant(model.target, TARGET_Q)  # c_0 = (1, 5), c_1 = (3, 1)
    online = ((0.5, -1.0), (2.0, 0.25))
    _set_constant(model.params, online)
    priors = _own_priors(model)
    obs, next_obs = _rows(model, INDICES, 0), _rows(model, INDICES, 1)
    with torch.no_grad():
        p_next = torch.stack([priors[k](next_obs[k])[:, 1] for k in range(2)]).double()  # pi(s') = 1
        p_now = torch.stack([priors[k](obs[k]) for k in range(2)]).double()
    assert (p_next[0] - p_next[1]).abs().max() > 1e-2  # the two priors differ
    _, actions, y = model.regression_targets(INDICES)
    r, t = _transitions(model, INDICES)
    c = torch.tensor([[5.0], [1.0]], dtype=torch.float64)  # c_k[pi(s')]
    np.testing.assert_allclose(y.squeeze(2).double().numpy(), (r + GAMMA * (1 - t) * (c + beta * p_next)).numpy(),
                               rtol=1e-5, atol=1e-5)
    q = torch.as_tensor(online, dtype=torch.float64)[:, None, :] + beta * p_now  # (K, B, A)
    q = q.gather(2, actions.long()).squeeze(2)
    losses = model.step(INDICES)
    np.testing.assert_allclose(losses.double().numpy(), (0.5 * (y.squeeze(2).double() - q) ** 2).mean(dim=1).numpy(),
                               rtol=1e-5, atol=1e-6)


def test_the_fitted_d3rlpy_members_predict_the_network_plus_its_prior():
    model = _model(2.0)
    for i in range(40):
        model.step(INDICES if i % 2 else INDICES.flip(1))
    states = torch.eye(2)
    expected = model.q_values(states)  # (K, 2 states, 2 actions), f + beta p
    with torch.no_grad():
        target = model._q(model.target, model.buffers, states.expand(2, -1, -1))
        target = target + 2.0 * torch.stack([p(states) for p in _own_priors(model)])
    model.write_back()
    for k, m in enumerate(model.members):
        with torch.no_grad():
            np.testing.assert_allclose(m.fqe.impl.modules.q_funcs[0](states).q_value.numpy(), expected[k].numpy(),
                                       rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(m.fqe.impl.modules.targ_q_funcs[0](states).q_value.numpy(), target[k].numpy(),
                                       rtol=1e-6, atol=1e-6)
        values = m.fqe.predict_value(states.numpy(), np.array([0, 1]))
        np.testing.assert_allclose(values, [expected[k, 0, 0].item(), expected[k, 1, 1].item()], rtol=1e-6, atol=1e-6)


def _fit_chain(table, scale, seed=5):
    from rlformulate.config.sections import CandidateConfig
    from rlformulate.formulation.spaces import build_space, offline_observations, projection_indices
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.policies.wrappers import ProjectedPolicy
    from tests.mdp import OneHotTablePolicy

    torch.set_num_threads(1)
    data = _chain(n_episodes=6)
    space = build_space(CandidateConfig(name="S", features=["s0", "s1"]), data.schema.features, 0)
    obs = offline_observations(space, data.frame, seed=0)
    policy = ProjectedPolicy(OneHotTablePolicy(np.array(table)), projection_indices(space, space))
    cfg = CFG.model_copy(update={"n_steps": 900, "n_steps_per_epoch": 300, "learning_rate": 3e-3, "batch_size": 8,
                                 "target_update_interval": 20, "ensemble": 5, "prior_scale": scale})
    return fit_fqe_ensemble(policy, obs, data, data.frame["r.task"].to_numpy(), cfg, GAMMA, seed,
                            obs[data.initial_rows()])[2].mean(axis=1)  # (K,) each member's V(s0)


def test_the_members_agree_where_the_data_pins_q_down_and_spread_by_the_prior_where_it_does_not():
    logged = {scale: _fit_chain((0, 0), scale) for scale in (0.0, 10.0)}
    for v in logged.values():  # every member at the DP value gamma * 1, with or without its prior
        np.testing.assert_allclose(v, GAMMA, atol=0.05)
    unlogged = {scale: _fit_chain((1, 1), scale) for scale in (0.0, 10.0)}
    assert np.std(unlogged[10.0]) > 3 * max(np.std(unlogged[0.0]), np.std(logged[10.0]), 0.02)


def test_beta_zero_is_todays_fit_bit_for_bit():
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.policies.wrappers import ProjectedPolicy
    from tests.mdp import COVERAGE_TABLE, OneHotTablePolicy
    from tests.ope.fqe.test_batched import CFG as BATCHED_CFG
    from tests.ope.fqe.test_batched import _setup

    from rlformulate.formulation.spaces import projection_indices

    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    rewards, init = data.frame["r.task"].to_numpy(), obs[data.initial_rows()]

    def fit(**update):
        return fit_fqe_ensemble(policy, obs, data, rewards, BATCHED_CFG.model_copy(update=update), mdp.gamma, 11, init)

    _, curve_default, default = fit()
    _, curve_zero, zero = fit(prior_scale=0.0)
    assert np.array_equal(default, zero) and curve_default == curve_zero
    _, _, with_prior = fit(prior_scale=1.0)
    assert not np.allclose(with_prior, default)


def test_a_prior_without_a_batched_ensemble_or_with_pessimism_is_refused_naming_the_field():
    from pathlib import Path

    from rlformulate import load_config
    from rlformulate.config import ConfigError

    quick = Path(__file__).resolve().parents[3] / "configs/lunarlander/state_space.quick.yaml"
    for bad in (["ope.fqe.prior_scale=1"], ["ope.fqe.prior_scale=1", "ope.fqe.ensemble=3",
                                             "ope.fqe.ensemble_mode=sequential"]):
        with pytest.raises(ConfigError, match=r"ope\.fqe\.prior_scale: prior_scale 1 > 0 needs ensemble >= 2"):
            load_config(quick, bad)
    with pytest.raises(ConfigError, match=r"ope\.fqe\.prior_scale: prior_scale 1 > 0 does not combine with pessimism"):
        load_config(quick, ["ope.fqe.prior_scale=1", "ope.fqe.ensemble=3", "ope.fqe.pessimism=0.5"])
    with pytest.raises(ConfigError, match=r"ope\.fqe\.prior_scale: Input should be greater than or equal to 0"):
        load_config(quick, ["ope.fqe.prior_scale=-1", "ope.fqe.ensemble=3"])
    assert load_config(quick, ["ope.fqe.prior_scale=10", "ope.fqe.ensemble=5"]).ope.fqe.prior_scale == 10
