import numpy as np
import pytest
import torch

from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.estimators import get_estimator
from rlformulate.ope.fqe.fit import initial_state_values
from rlformulate.ope.fqe.qmodel import FQEQModel
from rlformulate.ope.targets import EpsilonSoftGreedy

N, D, A = 64, 3, 4


@pytest.fixture(scope="module")
def tiny_fqe():
    import d3rlpy
    from d3rlpy.dataset import MDPDataset
    from d3rlpy.ope import DiscreteFQE, FQEConfig

    torch.set_num_threads(1)
    d3rlpy.seed(0)
    rng = np.random.default_rng(0)
    terminals = np.zeros(N, dtype=np.float32)
    terminals[15::16] = 1.0  # 4 episodes of 16 steps
    dataset = MDPDataset(
        observations=rng.normal(size=(N, D)).astype(np.float32),
        actions=rng.integers(0, A, size=(N, 1)),
        rewards=rng.normal(size=(N, 1)).astype(np.float32),
        terminals=terminals,
        action_size=A,
    )
    noop = d3rlpy.logging.NoopAdapterFactory()
    cql = d3rlpy.algos.DiscreteCQLConfig(batch_size=8).create(device="cpu:0")
    cql.fit(dataset, n_steps=20, n_steps_per_epoch=10, logger_adapter=noop, show_progress=False)
    fqe = DiscreteFQE(algo=cql, config=FQEConfig(batch_size=8, gamma=0.9), device="cpu:0")
    fqe.fit(dataset, n_steps=20, n_steps_per_epoch=10, logger_adapter=noop, show_progress=False)
    return cql, fqe, dataset


def test_q_values_are_fqe_predictions_for_every_action(tiny_fqe):
    _, fqe, dataset = tiny_fqe
    obs = dataset.episodes[0].observations
    q = FQEQModel(fqe).q_values(obs)
    assert q.shape == (len(obs), A)
    for a in range(A):
        assert np.allclose(q[:, a], fqe.predict_value(obs, np.full(len(obs), a)), atol=1e-6)
    assert np.ptp(q, axis=1).max() > 0  # not a constant stand-in


def test_dm_with_fqe_and_the_greedy_policy_is_the_mean_initial_value(tiny_fqe):
    cql, fqe, dataset = tiny_fqe
    obs = np.concatenate([e.observations for e in dataset.episodes])
    actions = np.concatenate([e.actions for e in dataset.episodes]).reshape(-1)
    batch = EpisodeBatch.from_arrays(obs, actions, np.zeros(N), np.full(N, 1.0 / A), np.zeros(N),
                                     np.repeat(np.arange(4), 16), A)
    greedy = EpsilonSoftGreedy(cql.predict, A, epsilon=0.0)
    dm = get_estimator("dm").estimate(batch, greedy, 0.9, FQEQModel(fqe))
    assert dm.value == pytest.approx(initial_state_values(fqe, batch.initial_observations).mean(), rel=1e-5)
