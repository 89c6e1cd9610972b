"""ope.fqe.standardize and time_feature: what FQE reads, what the policy reads, and a schedule FQE cannot see.

Known answer: every episode is 10 steps of one and the same observation, paying 1 for t < 5 and 0 after,
ending in a terminal at t = 9 (a schedule the observation does not show). The policy's value from the
first state is sum_{t<5} 0.9^t = 4.0951. Without the step, FQE has one state, whose Bellman equation
Q = E[r] + 0.9 * P(not terminal) * Q gives 0.5 / (1 - 0.9 * 0.9) = 2.6316 instead; with the step it is
the schedule's value.
"""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import FQEConfig
from rlformulate.ope.fqe.inputs import fqe_inputs, fqe_view
from tests.mdp import OneHotTablePolicy, logged_dataset


def schedule_data(n_episodes: int = 40):
    rng = np.random.default_rng(0)
    rows = [{"episode": e, "step": t, "x": 1.0, "action": int(rng.integers(2)), "r.task": float(t < 5),
             "terminal": t == 9, "truncated": False, "behavior_prob": 0.5}
            for e in range(n_episodes) for t in range(10)]
    return logged_dataset(rows, ["x"], 2, "schedule")


def fqe_value(data, **options) -> float:
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble

    torch.manual_seed(0)
    cfg = FQEConfig(n_steps=3000, n_steps_per_epoch=3000, learning_rate=3e-3, batch_size=64,
                    target_update_interval=20, hidden_units=[32, 32], loss="squared", lr_schedule="cosine", **options)
    obs = data.frame[["x"]].to_numpy(np.float32)
    policy, x, init = fqe_view(cfg, OneHotTablePolicy(np.array([0])), obs, data)
    return float(fit_fqe_ensemble(policy, x, data, data.frame["r.task"].to_numpy(), cfg, 0.9, 0, init)[2].mean())


@pytest.mark.slow
def test_the_step_lets_fqe_see_the_schedule():
    data = schedule_data()
    truth = sum(0.9 ** t for t in range(5))
    assert truth == pytest.approx(4.0951, abs=1e-4)
    assert fqe_value(data) == pytest.approx(0.5 / (1 - 0.81), abs=0.15)  # one state: the schedule averaged away
    assert fqe_value(data, time_feature=True, standardize=True) == pytest.approx(truth, abs=0.15)


def test_standardized_inputs_with_the_step_and_the_policy_sees_the_raw_union():
    obs = np.array([[1000.0, 0.0, 5.0], [3000.0, 1.0, 5.0], [2000.0, 1.0, 5.0]], np.float32)
    steps = np.array([0, 1, 2])
    cfg = FQEConfig(standardize=True, time_feature=True)
    inputs = fqe_inputs(cfg, obs, steps)
    x = inputs.transform(obs, steps)
    assert x.shape == (3, 4)
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-6)
    np.testing.assert_allclose(x[:, [0, 1, 3]].std(axis=0), 1.0, rtol=1e-5)
    assert np.all(x[:, 2] == 0.0)  # a constant column is only centred
    np.testing.assert_allclose(x[:, 3], [-1.2247449, 0.0, 1.2247449], rtol=1e-6)  # the step, z-scored

    seen = []

    class Recorder:
        observation_scaler = None

        def __init__(self):
            self.impl = self

        def predict_best_action(self, t):
            seen.append(t.numpy())
            return torch.zeros(len(t), dtype=torch.int64)

        def predict(self, a):
            seen.append(np.asarray(a))
            return np.zeros(len(a), dtype=np.int64)

    wrapped = inputs.wrap(Recorder())
    wrapped.impl.predict_best_action(torch.as_tensor(x))
    wrapped.predict(x)
    for s in seen:
        np.testing.assert_allclose(s, obs, rtol=1e-6)  # the policy reads the union observations, not the step


def test_without_the_options_fqe_reads_the_union_unchanged():
    data = schedule_data(2)
    obs = data.frame[["x"]].to_numpy(np.float32)
    policy = OneHotTablePolicy(np.array([0]))
    wrapped, x, init = fqe_view(FQEConfig(), policy, obs, data)
    assert wrapped is policy and x is obs and init.shape == (2, 1)
