"""The fast online DDQN loop: d3rlpy's DoubleDQN update on tensor batches, lockstep envs, episode boundaries."""

import copy

import d3rlpy
import gymnasium
import numpy as np
import pytest
import torch
from d3rlpy.algos import DoubleDQNConfig, LinearDecayEpsilonGreedy
from d3rlpy.dataset import TransitionMiniBatch
from d3rlpy.models.encoders import VectorEncoderFactory

from rlformulate.envs.lunarlander import make_env
from rlformulate.training.fast.loop import FusedAdam
from rlformulate.training.fast.online import ReplayTable, fit_online_fast


def _algo(seed: int = 3, target_update_interval: int = 2):
    d3rlpy.seed(seed)
    algo = DoubleDQNConfig(learning_rate=1e-3, batch_size=16, gamma=0.99, target_update_interval=target_update_interval,
                           encoder_factory=VectorEncoderFactory(hidden_units=[32, 32])).create(device=False)
    algo.build_with_env(make_env())
    return algo


def _filled_table(n: int = 400) -> ReplayTable:
    """Transitions of random Lunar Lander play, episodes ending in crashes and a 150-step time limit."""
    env = make_env(max_episode_steps=150)
    rng = np.random.default_rng(0)
    table = ReplayTable(n, 8)
    obs, _ = env.reset(seed=1)
    while table.size < n:
        a = int(rng.integers(4))
        nxt, r, term, trunc, _ = env.step(a)
        table.add(obs, a, r, nxt, term)
        obs = env.reset()[0] if term or trunc else nxt
    assert table.fields()[4].sum() > 0  # some terminal transitions
    return table


def _numpy_batch(batch) -> TransitionMiniBatch:
    """The same batch as stock d3rlpy's numpy mini-batch (what ``algo.update`` converts with ``from_batch``)."""
    def f(t):
        return t.numpy().copy()
    return TransitionMiniBatch(
        observations=f(batch.observations), actions=f(batch.actions), rewards=f(batch.rewards),
        next_observations=f(batch.next_observations), next_actions=f(batch.next_actions),
        terminals=f(batch.terminals), intervals=f(batch.intervals),
        transitions=[],
    )


def _params(algo) -> list[torch.Tensor]:
    m = algo.impl.modules
    return [p.detach().clone() for p in [*m.q_funcs.parameters(), *m.targ_q_funcs.parameters()]]


@pytest.mark.parametrize("fused", [False, True])
def test_update_equals_d3rlpy_double_dqn(fused):
    """impl.update on a ReplayTable batch == stock algo.update on the same batch: losses, weights, target syncs."""
    table = _filled_table()
    stock, fast = _algo(), _algo()
    for a, b in zip(_params(stock), _params(fast)):
        torch.testing.assert_close(a, b, rtol=0, atol=0)  # same seed, same initial weights
    adam = FusedAdam(fast.impl.modules if fused else None)
    np.random.seed(11)
    for _ in range(6):  # target_update_interval 2: syncs after grad steps 0, 2 and 4
        batch = table.sample(16)
        expected = stock.update(_numpy_batch(batch))
        got = fast.impl.update(batch, fast.grad_step)
        fast.set_grad_step(fast.grad_step + 1)
        if fused:
            assert got["loss"] == pytest.approx(expected["loss"], rel=1e-5)
        else:
            assert got == expected
    assert stock.grad_step == fast.grad_step == 6
    adam.remove()
    for a, b in zip(_params(stock), _params(fast)):
        torch.testing.assert_close(b, a, rtol=1e-5 if fused else 0, atol=1e-7 if fused else 0)
    # the last update moved the online network away from the target (a real step was compared)
    m = stock.impl.modules
    assert not torch.equal(next(m.q_funcs.parameters()), next(m.targ_q_funcs.parameters()))


def test_replay_is_fifo_and_batches_are_its_rows():
    table = ReplayTable(3, 2)
    for k in range(5):
        table.add(np.full(2, k), k % 4, float(k), np.full(2, k + 0.5), terminal=k == 4, env_index=k)
    obs, nxt, act, rew, term = table.fields()
    assert obs[:, 0].tolist() == [2.0, 3.0, 4.0]  # oldest first, the first two overwritten
    assert nxt[:, 0].tolist() == [2.5, 3.5, 0.0]  # a terminal transition's next observation is zeros
    assert act[:, 0].tolist() == [2.0, 3.0, 0.0] and rew[:, 0].tolist() == [2.0, 3.0, 4.0]
    assert term[:, 0].tolist() == [0.0, 0.0, 1.0]
    batch = table.batch(np.array([1, 1, 0]))  # rows 1 (k=4), 1, 0 (k=3)
    assert batch.observations[:, 0].tolist() == [4.0, 4.0, 3.0]
    assert batch.terminals[:, 0].tolist() == [1.0, 1.0, 0.0]
    assert batch.intervals.eq(1).all() and batch.next_actions.eq(0).all()


def test_lockstep_envs_log_each_env_episode_by_episode():
    """Every stored transition replays in a single env from its reset seed, with correct episode ends."""
    n_envs, n_steps, limit, seeds = 3, 1200, 100, [101, 202, 303]
    algo = _algo()
    envs = gymnasium.vector.SyncVectorEnv([lambda: make_env(max_episode_steps=limit) for _ in range(n_envs)])
    explorer = LinearDecayEpsilonGreedy(1.0, 1.0, 1)  # uniform actions: crashes and time limits
    np.random.seed(0)
    record = fit_online_fast(algo, envs, explorer, n_steps=n_steps, buffer_size=n_steps,
                             update_start_step=n_steps, reset_seeds=seeds)
    envs.close()
    table = record.replay
    assert record.steps == table.size == n_steps and record.grad_steps == 0
    obs, nxt, act, rew, term = (t.numpy() for t in table.fields())
    env_of = table.env_index[: table.size]
    n_terminated = n_truncated = 0
    for i, seed in enumerate(seeds):
        rows = np.flatnonzero(env_of == i)
        env = make_env(max_episode_steps=limit)
        o, _ = env.reset(seed=seed)
        ends = []
        for k in rows:
            np.testing.assert_array_equal(obs[k], o)
            o2, r, terminated, truncated, _ = env.step(int(act[k, 0]))
            assert rew[k, 0] == np.float32(r) and bool(term[k, 0]) == terminated
            np.testing.assert_array_equal(nxt[k], np.zeros(8, np.float32) if terminated else o2)
            if terminated or truncated:
                ends.append((terminated, truncated))
                o, _ = env.reset()  # gymnasium's autoreset: no seed, the env's own stream goes on
            else:
                o = o2
        env.close()
        logged = [(e.terminated, not e.terminated) for e in record.episodes if e.env_index == i]
        assert logged == [(t, tr and not t) for t, tr in ends]
        n_terminated += sum(t for t, _ in ends)
        n_truncated += sum(tr and not t for t, tr in ends)
    assert n_terminated > 0 and n_truncated > 0  # both kinds of episode end were exercised
    assert sum(e.length for e in record.episodes) <= n_steps
    assert [e.end_step for e in record.episodes] == sorted(e.end_step for e in record.episodes)


def test_fit_online_fast_trains_and_calls_back_every_step():
    algo = _algo(target_update_interval=50)
    envs = gymnasium.vector.SyncVectorEnv([lambda: make_env() for _ in range(2)])
    before = copy.deepcopy(_params(algo))
    seen = []
    record = fit_online_fast(algo, envs, LinearDecayEpsilonGreedy(1.0, 0.1, 200), n_steps=300, buffer_size=1000,
                             update_start_step=100, reset_seeds=[1, 2], callback=lambda a, step: seen.append(step))
    envs.close()
    assert seen == list(range(1, 301))
    # updates start once total_step > update_start_step and the replay holds more than batch_size
    assert record.grad_steps == algo.grad_step == 200
    assert not torch.equal(before[0], _params(algo)[0])


def test_soft_target_is_polyak_averaging_and_replaces_hard_copies():
    from rlformulate.training.fast.online import _SoftTarget

    table = _filled_table()
    algo = _algo(target_update_interval=2)
    impl, m = algo.impl, algo.impl.modules
    soft = _SoftTarget(impl, 0.25)
    np.random.seed(5)
    expected = None
    for step in range(4):
        impl.update(table.sample(16), step)
        online = [p.detach().clone() for p in m.q_funcs.parameters()]
        if step == 0:  # the impl's hard copy at grad step 0 still happens: target = online
            expected = online
        else:  # steps 1..3: no hard copy (step 2 would be one without soft updates), only Polyak averaging
            expected = [0.75 * e + 0.25 * o for e, o in zip(expected, online)]
        soft.step()
        for e, t in zip(expected, m.targ_q_funcs.parameters()):
            torch.testing.assert_close(t.detach(), e)
    soft.remove()
    assert impl._target_update_interval == 2
    with pytest.raises(ValueError, match="target_tau"):
        _SoftTarget(impl, 1.5)
