"""The batched FQE ensemble equals K separate d3rlpy fits on the same resamples (rlformulate.ope.fqe.batched).

On the stochastic MDP of tests/mdp.py, ``fit_fqe_ensemble`` with ``ensemble_mode: batched`` and with
``sequential`` (K stock DiscreteFQE fits one after another, through the fast trainer) fit K = 3 members
on the same episode resamples from the same seeds: their V(s0) at every logged initial state, their
per-epoch curves and their Q-values on every state must agree to 1e-5. Few steps, a small network
and a large learning rate, so that the fits move far from their initial weights (a wrong target sync,
minibatch or initial weights shows at once) while float rounding stays below the tolerance.
"""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import CandidateConfig, FQEConfig
from rlformulate.formulation.spaces import (
    build_space,
    offline_observations,
    projection_indices,
)
from rlformulate.ope.fqe.fit import fit_fqe_ensemble
from rlformulate.ope.fqe.qmodel import FQEQModel
from rlformulate.policies.wrappers import ProjectedPolicy
from tests.mdp import COVERAGE_MU, COVERAGE_TABLE, OneHotTablePolicy, make_coverage_mdp

CFG = FQEConfig(n_steps=90, n_steps_per_epoch=30, learning_rate=1e-2, batch_size=32, target_update_interval=7,
                hidden_units=[16, 16], ensemble=3, compile=False)


class SoftTablePolicy:
    """A stochastic target policy: pi(. | s) = probs[s] over one-hot state features."""

    observation_scaler = None

    def __init__(self, probs: np.ndarray):
        self.probs = torch.as_tensor(np.asarray(probs, dtype=np.float32))
        self.impl = self

    def target_action_probs(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B, A)
        return self.probs[x[:, :len(self.probs)].argmax(dim=1)]

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.probs[torch.as_tensor(x)[:, :len(self.probs)].argmax(dim=1)].argmax(dim=1).numpy()


def _setup(n_episodes=40, seed=3):
    torch.set_num_threads(1)
    mdp = make_coverage_mdp()
    data = mdp.log(COVERAGE_MU, n_episodes, seed=seed)
    space = build_space(CandidateConfig(name="S", features=mdp.features), data.schema.features, 0)
    obs = offline_observations(space, data.frame, seed=0)
    return mdp, data, space, obs


def _both(policy, data, obs, gamma, cfg=CFG, seed=11):
    rewards = data.frame["r.task"].to_numpy()
    init = obs[data.initial_rows()]
    out = {}
    for mode in ("sequential", "batched"):
        fqe, curve, values = fit_fqe_ensemble(policy, obs, data, rewards, cfg.model_copy(update={"ensemble_mode": mode}),
                                              gamma, seed, init)
        out[mode] = (fqe, np.asarray(curve), values)
    return out


def test_batched_ensemble_equals_k_separate_fits_for_a_greedy_policy():
    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    out = _both(policy, data, obs, mdp.gamma)
    (f_seq, c_seq, v_seq), (f_bat, c_bat, v_bat) = out["sequential"], out["batched"]
    assert v_seq.shape == v_bat.shape == (3, len(data.initial_rows()))
    assert len(c_seq) == len(c_bat) == 3  # member 0's curve, one point per epoch
    np.testing.assert_allclose(v_bat, v_seq, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(c_bat, c_seq, rtol=1e-5, atol=1e-5)
    states = np.eye(mdp.n_states, dtype=np.float32)
    np.testing.assert_allclose(FQEQModel(f_bat, 3).q_values(states), FQEQModel(f_seq, 3).q_values(states),
                               rtol=1e-5, atol=1e-5)
    # the members differ from each other (different resamples and seeds) and moved far from their start
    assert np.ptp(v_seq.mean(axis=1)) > 1e-2
    assert abs(c_seq[-1] - c_seq[0]) > 1e-2


def test_batched_ensemble_equals_k_separate_fits_for_a_stochastic_policy():
    mdp, data, _, obs = _setup(seed=4)
    probs = np.full((mdp.n_states, mdp.n_actions), 0.1)
    probs[np.arange(mdp.n_states), COVERAGE_TABLE] = 0.8
    out = _both(SoftTablePolicy(probs), data, obs, mdp.gamma)
    np.testing.assert_allclose(out["batched"][2], out["sequential"][2], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out["batched"][1], out["sequential"][1], rtol=1e-5, atol=1e-5)


def test_a_different_target_update_interval_is_detected():
    """The comparison can fail: the batched fit with another target period is not the sequential one."""
    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    rewards = data.frame["r.task"].to_numpy()
    init = obs[data.initial_rows()]
    _, _, seq = fit_fqe_ensemble(policy, obs, data, rewards, CFG.model_copy(update={"ensemble_mode": "sequential"}),
                                 mdp.gamma, 11, init)
    _, _, bat = fit_fqe_ensemble(policy, obs, data, rewards,
                                 CFG.model_copy(update={"ensemble_mode": "batched", "target_update_interval": 8}),
                                 mdp.gamma, 11, init)
    assert np.max(np.abs(bat - seq)) > 1e-3


@pytest.mark.parametrize("k", [1, 2])
def test_small_ensembles_run_batched(k):
    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    out = _both(policy, data, obs, mdp.gamma, CFG.model_copy(update={"ensemble": k}))
    np.testing.assert_allclose(out["batched"][2], out["sequential"][2], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("update", [{"loss": "squared"}, {"target_tau": 0.05}, {"weight_decay": 1e-2},
                                    {"layer_norm": True}, {"lr_schedule": "cosine"}])
def test_the_regression_options_run_batched_as_sequential_fits(update):
    """loss, target_tau, weight_decay (rlformulate.ope.fqe.regression), layer_norm (a network that runs through
    vmap, not the plain-MLP matmuls) and the cosine learning-rate schedule mean the same in the batched model."""
    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    out = _both(policy, data, obs, mdp.gamma, CFG.model_copy(update=update))
    np.testing.assert_allclose(out["batched"][2], out["sequential"][2], rtol=1e-5, atol=1e-5)
    plain = _both(policy, data, obs, mdp.gamma, CFG.model_copy(update={"ensemble_mode": "batched"}))
    assert np.max(np.abs(out["batched"][2] - plain["batched"][2])) > 1e-3  # the option changed the fit


def test_the_cosine_schedule_anneals_the_learning_rate_to_zero_over_n_steps():
    """A cosine fit ends at learning rate 0 (T_max = n_steps), a constant one where it began. (That the batched
    model follows the same schedule is the equality test above.)"""
    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    rewards, init = data.frame["r.task"].to_numpy(), obs[data.initial_rows()]
    for schedule, last in (("constant", CFG.learning_rate), ("cosine", 0.0)):
        cfg = CFG.model_copy(update={"ensemble": 1, "lr_schedule": schedule})
        fqe, _, _ = fit_fqe_ensemble(policy, obs, data, rewards, cfg, mdp.gamma, 11, init)
        assert fqe.impl.modules.optim.optim.param_groups[0]["lr"] == pytest.approx(last, abs=1e-12)


@pytest.mark.parametrize("layer_norm", [False, True])
def test_the_vmap_path_equals_the_sequential_fits_too(monkeypatch, layer_norm):
    """Networks other than d3rlpy's MLP run through torch.func.vmap; forced here on the MLP."""
    from rlformulate.ope.fqe import batched

    monkeypatch.setattr(batched, "_linear_relu_layers", lambda module: None)
    mdp, data, space, obs = _setup()
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    out = _both(policy, data, obs, mdp.gamma, CFG.model_copy(update={"layer_norm": layer_norm}))
    np.testing.assert_allclose(out["batched"][2], out["sequential"][2], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out["batched"][1], out["sequential"][1], rtol=1e-5, atol=1e-5)


def test_layer_norm_puts_a_layernorm_after_each_hidden_layer():
    from rlformulate.ope.fqe.build import make_fqe

    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(*(_setup()[2],) * 2))
    kinds = {}
    for flag in (False, True):
        fqe = make_fqe(policy, CFG.model_copy(update={"layer_norm": flag}), 0.9)
        fqe.create_impl((5,), 3)
        kinds[flag] = [type(m).__name__ for m in fqe.impl.modules.q_funcs[0].modules()]
    assert kinds[True].count("LayerNorm") == 2 and kinds[True].count("Linear") == 3
    assert "LayerNorm" not in kinds[False]  # the default stays d3rlpy's plain MLP


def test_layer_norm_runs_on_the_batched_matmuls():
    """The LayerNorm MLP takes the baddbmm path, not vmap (test_the_regression_options_... checks its numbers)."""
    from rlformulate.ope.fqe import batched
    from rlformulate.ope.fqe.build import make_fqe

    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(*(_setup()[2],) * 2))
    fqe = make_fqe(policy, CFG.model_copy(update={"layer_norm": True}), 0.9)
    fqe.create_impl((5,), 3)
    layers = batched._linear_relu_layers(batched._QValues(fqe.impl.modules.q_funcs[0]))
    assert [after for _, _, after in layers] == ["relu+ln:q._encoder._layers.2", "relu+ln:q._encoder._layers.5", None]
