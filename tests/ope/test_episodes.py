import numpy as np
import pytest

from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.targets import EpsilonSoftGreedy, TabularPolicy


def three_episodes() -> EpisodeBatch:
    # lengths 2, 3, 1; rewards equal to 10 * episode + step
    ids = np.array([7, 7, 3, 3, 3, 9])
    steps = np.array([0, 1, 0, 1, 2, 0])
    ep = np.array([0, 0, 1, 1, 1, 2])
    return EpisodeBatch.from_arrays(
        observations=np.stack([ep, steps], axis=1), actions=np.array([0, 1, 1, 0, 1, 0]),
        rewards=10.0 * ep + steps, behavior_probs=np.full(6, 0.5),
        terminals=np.array([0, 1, 0, 0, 0, 1]), episode_ids=ids, action_size=2,
    )


def test_from_arrays_groups_contiguous_episodes():
    b = three_episodes()
    assert b.n_episodes == 3 and b.n_steps == 6 and b.action_size == 2
    assert b.episode_starts.tolist() == [0, 2, 5, 6]
    assert b.lengths.tolist() == [2, 3, 1]
    assert b.steps.tolist() == [0, 1, 0, 1, 2, 0]
    assert b.observations.dtype == np.float32 and b.actions.dtype == np.int64


def test_pad_and_discounted_returns():
    b = three_episodes()
    padded = b.pad(b.rewards, fill=-1.0)
    assert padded.tolist() == [[0, 1, -1], [10, 11, 12], [20, -1, -1]]
    assert b.mask.sum() == 6
    assert b.discounted_returns(0.5).tolist() == [0 + 0.5, 10 + 5.5 + 3.0, 20]


def test_subset_takes_whole_episodes_in_order_with_repeats():
    s = three_episodes().subset([2, 1, 2])
    assert s.lengths.tolist() == [1, 3, 1]
    assert s.rewards.tolist() == [20, 10, 11, 12, 20]
    assert s.terminals.tolist() == [True, False, False, False, True]
    with pytest.raises(IndexError):
        three_episodes().subset([3])


def test_bad_inputs_name_the_field_and_row():
    b = three_episodes()
    with pytest.raises(ValueError, match="contiguous"):
        EpisodeBatch.from_arrays(b.observations, b.actions, b.rewards, b.behavior_probs,
                                 b.terminals, np.array([1, 1, 2, 2, 1, 3]), 2)
    with pytest.raises(ValueError, match="behavior_probs, row 4"):
        EpisodeBatch.from_arrays(b.observations, b.actions, b.rewards, [0.5] * 4 + [0.0, 0.5],
                                 b.terminals, np.arange(6), 2)
    with pytest.raises(ValueError, match="actions, row 1: action 2"):
        EpisodeBatch.from_arrays(b.observations, [0, 2, 0, 0, 0, 0], b.rewards, b.behavior_probs,
                                 b.terminals, np.arange(6), 2)


def test_epsilon_soft_greedy_probabilities():
    pi = EpsilonSoftGreedy(lambda obs: obs[:, 0].astype(int), action_size=4, epsilon=0.2)
    p = pi.action_probs(np.array([[0.0], [3.0]]))
    assert np.allclose(p, [[0.85, 0.05, 0.05, 0.05], [0.05, 0.05, 0.05, 0.85]])
    with pytest.raises(ValueError, match="epsilon"):
        EpsilonSoftGreedy(lambda obs: obs, 4, epsilon=1.5)


def test_tabular_policy_looks_up_states():
    pi = TabularPolicy(np.array([[1.0, 0.0], [0.25, 0.75]]), lambda obs: obs[:, 0].astype(int))
    assert pi.action_probs(np.array([[1.0], [0.0]])).tolist() == [[0.25, 0.75], [1.0, 0.0]]
    with pytest.raises(ValueError, match="rows summing to 1"):
        TabularPolicy(np.array([[0.5, 0.6]]), lambda obs: obs)
