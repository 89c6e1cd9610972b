"""FQE's regression loss (rlformulate.ope.fqe.regression): squared loss fits the mean, d3rlpy's Huber does not.

A two-step chain with a skewed reward, like a lander's rare crash: state s0 --(r = 0)--> s1, then s1 ends
the episode with reward +1 (probability 0.9) or -20 (0.1). With gamma 0.9 the value of the logged data's
own MDP is V(s1) = mean of the logged s1 rewards and V(s0) = 0.9 V(s1) (about -0.99 in expectation).
Huber (beta 1) regression solves 0.9 psi(1 - q) + 0.1 psi(-20 - q) = 0 instead: q = 1 - 1/9 = 0.889
for s1, so V(s0) = 0.8 (a +1.8 bias, upward because the rare outcome is the bad one). FQE with
``loss: squared`` must land on the data's mean, d3rlpy's Huber on the Huber point.
"""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import FQEConfig
from tests.mdp import fqe_initial_values, logged_dataset

GAMMA = 0.9


def skewed_chain(n_episodes: int, seed: int):
    rng = np.random.default_rng(seed)
    rows = []
    for ep in range(n_episodes):
        crash = rng.random() < 0.1
        rows.append({"episode": ep, "step": 0, "s0": 1.0, "s1": 0.0, "action": 0, "r.task": 0.0,
                     "terminal": False, "truncated": False, "behavior_prob": 1.0})
        rows.append({"episode": ep, "step": 1, "s0": 0.0, "s1": 1.0, "action": 0, "r.task": -20.0 if crash else 1.0,
                     "terminal": True, "truncated": False, "behavior_prob": 1.0})
    return logged_dataset(rows, ["s0", "s1"], 2, "skewed-chain")  # action 1 is never logged


CFG = FQEConfig(n_steps=3000, n_steps_per_epoch=1000, learning_rate=3e-3, batch_size=64, target_update_interval=50,
                hidden_units=[16], compile=False)


def test_squared_loss_fits_the_mean_and_huber_the_huber_point():
    torch.set_num_threads(1)
    data = skewed_chain(400, seed=0)
    r1 = data.frame.loc[data.frame["step"] == 1, "r.task"].to_numpy()
    truth = GAMMA * r1.mean()  # the logged MDP's exact V(s0)
    table = np.array([0, 0])
    cfg = CFG
    squared = fqe_initial_values(data, table, cfg.model_copy(update={"loss": "squared"}), GAMMA, 0).mean()
    huber = fqe_initial_values(data, table, cfg, GAMMA, 0).mean()
    crash_share = np.mean(r1 < 0)
    q1 = 1 - crash_share / (1 - crash_share)  # the Huber M-estimate of s1's reward while |1 - q1| < 1
    assert abs(squared - truth) < 0.15, (squared, truth)
    assert abs(huber - GAMMA * q1) < 0.15, (huber, GAMMA * q1)
    assert huber - squared > 1.0  # the bias is large and upward


def test_soft_target_updates_reach_the_same_fixed_point():
    torch.set_num_threads(1)
    data = skewed_chain(400, seed=1)
    truth = GAMMA * data.frame.loc[data.frame["step"] == 1, "r.task"].mean()
    cfg = CFG.model_copy(update={"loss": "squared", "target_tau": 0.02})
    soft = fqe_initial_values(data, np.array([0, 0]), cfg, GAMMA, 0).mean()
    assert abs(soft - truth) < 0.15, (soft, truth)


def test_an_unknown_loss_is_refused():
    from rlformulate.ope.fqe.regression import TunedDiscreteFQE

    with pytest.raises(ValueError, match="loss 'l1'"):
        TunedDiscreteFQE(algo=None, config=None, loss="l1")
