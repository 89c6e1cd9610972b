"""FQE's settings chosen on held-out episodes (BVFT) pick the setting whose Q is closest to the true Q^pi (tabular MDP).

The MDP is tests/mdp.py's coverage MDP (6 states, 3 actions, gamma 0.9, stochastic transitions and
rewards); its Q^pi(s, a) = r(s, a) + gamma * sum_s' P(s' | s, a) V^pi(s') is exact (the Bellman
equations solved by linear algebra). The grid has four settings that fit Q^pi to different degrees:
a good fit, a slower one, one that never refreshes its target network after the first step (it
regresses on r + gamma * Q_init) and one that has barely moved from its initial weights. The score
sees only the logged data; the test compares its choice with the truth's.
"""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import (
    CandidateConfig,
    FQEConfig,
    FQESelectConfig,
    FQESetting,
)
from rlformulate.formulation.spaces import (
    build_space,
    offline_observations,
    projection_indices,
)
from rlformulate.ope.fqe.fit import fit_fqe
from rlformulate.ope.fqe.qmodel import FQEQModel
from rlformulate.ope.fqe.select import (
    apply_setting,
    held_out_td_error,
    select_fqe_setting,
    setting_name,
    split_episodes,
)
from rlformulate.policies.wrappers import ProjectedPolicy
from tests.mdp import COVERAGE_MU, COVERAGE_TABLE, OneHotTablePolicy, make_coverage_mdp

GRID = [
    FQESetting(name="good", learning_rate=1e-2, target_update_interval=20, n_steps=1500),
    FQESetting(name="slow", learning_rate=3e-4, target_update_interval=20, n_steps=1500),
    FQESetting(name="frozen_target", learning_rate=1e-2, target_update_interval=100_000, n_steps=1500),
    FQESetting(name="barely", learning_rate=1e-4, target_update_interval=20, n_steps=300),
]
BASE = FQEConfig(n_steps=1500, n_steps_per_epoch=300, learning_rate=1e-3, batch_size=64, target_update_interval=20,
                 hidden_units=[32], compile=False, select=FQESelectConfig(grid=GRID, holdout=0.3))


@pytest.fixture(scope="module")
def problem():
    torch.set_num_threads(1)
    mdp = make_coverage_mdp()
    data = mdp.log(COVERAGE_MU, 200, seed=21)
    space = build_space(CandidateConfig(name="S", features=mdp.features), data.schema.features, 0)
    obs = offline_observations(space, data.frame, seed=0)
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    pi = np.eye(mdp.n_actions)[COVERAGE_TABLE]
    q_true = mdp.reward_mean + mdp.gamma * mdp.transitions[:, :, :-1] @ mdp.state_values(pi)  # (S, A)
    return mdp, data, obs, policy, q_true


def _distance(fqe, q_true) -> float:
    """RMSE of Q over every (s, a): the behaviour policy takes every action in every state."""
    q = FQEQModel(fqe, q_true.shape[1]).q_values(np.eye(q_true.shape[0], dtype=np.float32))
    return float(np.sqrt(np.mean((q - q_true) ** 2)))


def test_the_score_picks_the_setting_closest_to_the_true_q(problem):
    from rlformulate.data.table import to_mdp_dataset

    mdp, data, obs, policy, q_true = problem
    rewards = data.frame["r.task"].to_numpy()
    chosen_cfg, sel = select_fqe_setting(policy, obs, data, rewards, BASE, mdp.gamma, seed=0)
    assert set(sel.scores) == {"good", "slow", "frozen_target", "barely"}
    # the truth, from the same fits: refit each setting on the training episodes and measure its Q against Q^pi
    train, _ = split_episodes(data.frame["episode"].to_numpy(), 0.3, 0)
    sub = data.__class__(data.frame.iloc[train].reset_index(drop=True), data.schema, data.path, data.fingerprint)
    ds = to_mdp_dataset(obs[train], sub, rewards[train])
    init = obs[train][sub.frame["step"].to_numpy() == 0]
    distance = {}
    for s in GRID:
        fqe, _ = fit_fqe(policy, ds, apply_setting(BASE, s), mdp.gamma, 0, init)
        distance[s.name] = _distance(fqe, q_true)
    print("held-out score:", sel.scores, "RMSE to Q^pi:", distance)
    assert sel.chosen == min(distance, key=distance.get)
    assert chosen_cfg.learning_rate == 1e-2 and chosen_cfg.target_update_interval == 20
    # and the ranking of the clearly bad settings agrees too
    assert sel.scores["barely"] > sel.scores[sel.chosen] and sel.scores["frozen_target"] > sel.scores[sel.chosen]
    assert sel.metrics() == {f"fqe.select.{k}.score": v for k, v in sel.scores.items()}
    assert sel.params() == {"fqe.select.chosen": sel.chosen}


def test_the_td_error_of_the_true_q_is_the_target_noise(problem):
    """Hand-checkable: for Q = Q^pi exactly, the held-out TD error is the variance of r + gamma V(s')."""
    mdp, data, obs, policy, q_true = problem
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.ope.fqe.fit import fit_fqe

    rewards = data.frame["r.task"].to_numpy()
    fqe, _ = fit_fqe(policy, to_mdp_dataset(obs, data, rewards), apply_setting(BASE, GRID[0]), mdp.gamma, 0,
                     obs[data.initial_rows()])
    with torch.no_grad():  # overwrite the network with the exact table: one hidden layer of one-hot pass-through
        q_func = fqe.impl.modules.q_funcs[0]
        layer = q_func._encoder._layers[0]
        layer.weight.zero_(), layer.bias.zero_()
        layer.weight[: mdp.n_states, : mdp.n_states] = torch.eye(mdp.n_states)
        q_func._fc.weight.zero_()
        q_func._fc.weight[:, : mdp.n_states] = torch.as_tensor(q_true.T, dtype=torch.float32)
        q_func._fc.bias.zero_()
    score = held_out_td_error(fqe, policy, to_mdp_dataset(obs, data, rewards), mdp.gamma)
    v = mdp.state_values(np.eye(mdp.n_actions)[COVERAGE_TABLE])
    p = mdp.transitions  # (S, A, S + 1), terminal value 0
    v_ext = np.append(v, 0.0)
    var_next = (p * v_ext**2).sum(axis=2) - ((p * v_ext).sum(axis=2)) ** 2  # Var(V(s') | s, a)
    s = obs.argmax(axis=1)
    a = data.frame["action"].to_numpy()
    # E[TD^2] = reward noise sd^2 + gamma^2 Var(V(s')) averaged over the logged (s, a) (timeout rows have none here)
    expected = mdp.reward_sd**2 + mdp.gamma**2 * var_next[s, a].mean()
    assert score == pytest.approx(expected, rel=0.1)


def test_setting_names_and_the_split():
    assert setting_name(FQESetting(learning_rate=3e-4, target_update_interval=200)) == "lr0.0003_tui200"
    assert setting_name(FQESetting(hidden_units=[64, 64])) == "h64x64"
    assert setting_name(FQESetting(name="mine", n_steps=5)) == "mine"
    episodes = np.repeat(np.arange(10), 3)
    train, held = split_episodes(episodes, 0.2, 0)
    assert len(np.unique(episodes[held])) == 2 and not set(episodes[train]) & set(episodes[held])
    assert np.array_equal(np.sort(np.concatenate([train, held])), np.arange(30))
    with pytest.raises(ValueError, match="at least 2 episodes"):
        split_episodes(np.zeros(5), 0.2, 0)


def test_a_bad_grid_names_the_field():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="learning_rate"):
        FQEConfig(select={"grid": [{"learning_rate": -1}, {"learning_rate": 1e-3}]})
    with pytest.raises(ValidationError, match="grid"):
        FQEConfig(select={"grid": [{"learning_rate": 1e-3}]})
    with pytest.raises(ValidationError, match="gamma"):
        FQEConfig(select={"grid": [{"gamma": 0.5}, {"learning_rate": 1e-3}]})


@pytest.mark.parametrize("config", ["reward.quick.yaml", "ope_quality.quick.yaml"])
def test_other_study_kinds_refuse_the_selection_by_name(config):
    from pathlib import Path

    from rlformulate import load_config
    from rlformulate.config import ConfigError

    path = Path(__file__).resolve().parents[3] / "configs/lunarlander" / config
    with pytest.raises(ConfigError, match="ope.fqe.select: .*state-space studies only"):
        load_config(path, ["ope.fqe.select={grid: [{learning_rate: 1.0e-3}, {learning_rate: 1.0e-4}]}"])
