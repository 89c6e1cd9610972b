"""The fast sampler gives d3rlpy's transitions: same next observations, terminals, dropped timeouts, same draws."""

import numpy as np
import pytest
import torch
from scipy.stats import chisquare

from rlformulate.training.fast import TransitionSampler, UnsupportedDataset

# (length, end) of each episode; a timeout episode of length 1 has no transition at all
EPISODES = [(4, "terminal"), (3, "timeout"), (1, "terminal"), (1, "timeout"), (5, "timeout"), (2, "terminal")]


def make_dataset(episodes=EPISODES, dim=3, action_size=4):
    """Observation row t is [t, t + 0.25, t + 0.5]: every step is identifiable by its first feature."""
    from d3rlpy.dataset import MDPDataset

    n = sum(length for length, _ in episodes)
    obs = np.arange(n, dtype=np.float32)[:, None] + 0.25 * np.arange(dim, dtype=np.float32)[None, :]
    actions = (np.arange(n) % action_size).reshape(-1, 1)
    rewards = (10.0 + np.arange(n, dtype=np.float32)).reshape(-1, 1)
    terminals, timeouts = np.zeros(n, np.float32), np.zeros(n, np.float32)
    end = -1
    for length, kind in episodes:
        end += length
        (terminals if kind == "terminal" else timeouts)[end] = 1.0
    return MDPDataset(obs, actions, rewards, terminals, timeouts, action_size=action_size)


def expected_transitions(episodes=EPISODES):
    """Hand-written d3rlpy semantics: (step, next step or None for zeros, terminal) per transition, in order."""
    out, start = [], 0
    for length, kind in episodes:
        for t in range(length if kind == "terminal" else length - 1):
            last = kind == "terminal" and t == length - 1
            out.append((start + t, None if last else start + t + 1, float(last)))
        start += length
    return out


def test_every_transition_matches_the_hand_written_semantics():
    ds = make_dataset()
    s = TransitionSampler(ds)
    want = expected_transitions()
    assert s.n_transitions == len(want) == ds.transition_count == 13  # 4 + 2 + 1 + 0 + 4 + 2
    b = s.batch(np.arange(s.n_transitions))
    for i, (step, nxt, term) in enumerate(want):
        assert b.observations[i, 0].item() == step
        assert b.actions[i, 0].item() == step % 4 and b.rewards[i, 0].item() == 10 + step
        assert b.terminals[i, 0].item() == term
        if nxt is None:  # a terminal episode's last transition: zero next observation and action
            assert torch.equal(b.next_observations[i], torch.zeros(3)) and b.next_actions[i, 0].item() == 0
        else:
            assert b.next_observations[i, 0].item() == nxt and b.next_actions[i, 0].item() == nxt % 4
    # the last step of every timeout episode never appears as an observation
    starts = np.cumsum([0] + [length for length, _ in EPISODES])
    dropped = {starts[k + 1] - 1 for k, (_, kind) in enumerate(EPISODES) if kind == "timeout"}
    assert dropped.isdisjoint(b.observations[:, 0].long().tolist())
    assert torch.equal(b.intervals, torch.ones(13, 1)) and torch.equal(b.returns_to_go, torch.zeros(13, 1))


def test_every_transition_matches_d3rlpys_transition_picker():
    ds = make_dataset()
    b = TransitionSampler(ds).batch(np.arange(ds.transition_count))
    for i in range(ds.transition_count):
        episode, j = ds.buffer[i]
        t = ds.transition_picker(episode, j)
        assert np.array_equal(b.observations[i].numpy(), t.observation)
        assert np.array_equal(b.next_observations[i].numpy(), t.next_observation)
        assert b.actions[i, 0].item() == float(t.action[0]) and b.next_actions[i, 0].item() == float(t.next_action[0])
        assert b.rewards[i, 0].item() == float(t.reward[0]) and b.terminals[i, 0].item() == t.terminal


def test_same_seed_gives_the_very_batches_stock_d3rlpy_samples():
    from d3rlpy.torch_utility import TorchMiniBatch

    ds = make_dataset()
    s = TransitionSampler(ds)
    for seed in range(5):
        np.random.seed(seed)
        stock = TorchMiniBatch.from_batch(ds.sample_transition_batch(7), gamma=0.99, compute_returns_to_go=False,
                                          device="cpu:0")
        np.random.seed(seed)
        fast = s.sample(7)
        for field in ("observations", "actions", "rewards", "next_observations", "next_actions", "terminals",
                      "intervals", "returns_to_go"):
            got, want = getattr(fast, field), getattr(stock, field)
            assert got.dtype == want.dtype and torch.equal(got, want), field


def test_draws_are_uniform_over_transitions():
    ds = make_dataset()
    s = TransitionSampler(ds)
    np.random.seed(0)
    steps = torch.cat([s.sample(1000).observations[:, 0] for _ in range(110)]).long().numpy()
    want = [step for step, _, _ in expected_transitions()]
    counts = np.array([(steps == k).sum() for k in want])
    assert counts.sum() == len(steps)  # nothing outside the 13 transitions (no dropped timeout step)
    assert chisquare(counts).pvalue > 1e-3  # 8.5k expected per cell: a 10% bias would give p ~ 0


def test_unsupported_picker_is_refused_with_the_way_out():
    from d3rlpy.dataset import FrameStackTransitionPicker, InfiniteBuffer, ReplayBuffer

    ds = make_dataset()
    other = ReplayBuffer(InfiniteBuffer(), episodes=ds.episodes, transition_picker=FrameStackTransitionPicker(2),
                         action_space=ds.dataset_info.action_space, action_size=4)
    with pytest.raises(UnsupportedDataset, match="trainer='d3rlpy'"):
        TransitionSampler(other)
