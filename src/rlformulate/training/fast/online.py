"""d3rlpy's online Q-learning loop (``QLearningAlgoBase.fit_online``) with envs in lockstep and a tensor replay.

What defines the algorithm stays d3rlpy's: the impl's ``update`` (for ``DoubleDQN``: the double-DQN
target, the Huber TD loss, the optimizer step, the hard target sync every
``target_update_interval`` gradient steps), the grad-step counter, the explorer
(``explorer.sample(algo, obs, step)``), and the schedule of ``fit_online`` with
``update_interval=1, n_updates=1``: one gradient step per environment step once
``total_step > update_start_step`` and the replay holds more than ``batch_size`` transitions, the
callback after every environment step. What changes is how the work is done:

- the envs are a gymnasium vector env stepped in lockstep (``SyncVectorEnv``, next-step autoreset as
  in gymnasium 1.0.0), so one ``algo.predict`` call chooses the actions of every env;
- the replay is one preallocated tensor (``ReplayTable``, FIFO) and a batch is one ``index_select``,
  instead of d3rlpy's ``ReplayBuffer`` building every batch one transition at a time;
- ``FusedAdam`` and, with ``compile=True``, ``CompiledLosses`` (the impl's own ``compute_target`` and
  ``compute_loss`` through ``torch.compile``), as in the offline fast path (``fast.loop``).

The transitions a tick yields are handled one at a time, in env order: stored, counted, one
gradient step, the callback. So a checkpoint taken by the callback at step ``k`` has had exactly the
gradient steps stock ``fit_online`` would have given it by step ``k``; only the actions of one tick
come from the same model (at most ``n_envs - 1`` steps older than stock's).

One difference in what is stored: the last transition of an episode that hit the time limit is
kept, with its real next observation and ``terminal = 0`` (gymnasium returns it), where d3rlpy's
``ReplayBuffer`` drops it because ``clip_episode(False)`` has no next observation. A terminal
transition is stored as d3rlpy stores it: next observation zeros, ``terminal = 1``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from d3rlpy.torch_utility import TorchMiniBatch
from tqdm.auto import tqdm

from rlformulate.training.fast.loop import CompiledLosses, FusedAdam, _Attribute

__all__ = ["OnlineEpisode", "OnlineRecord", "ReplayTable", "fit_online_fast"]


class ReplayTable:
    """FIFO replay of transitions in one preallocated tensor; ``sample(batch_size)`` -> ``TorchMiniBatch``.

    A row is ``observation (D), next_observation (D), action (1), reward (1), terminal (1)``;
    ``env_index`` says which env each row came from (for checks; not used by training). Once full,
    the oldest row is overwritten, as d3rlpy's ``FIFOBuffer`` drops its oldest transitions (it drops
    whole episodes; here single transitions go). Memory: ``capacity * (2 * D + 3) * 4`` bytes.
    """

    def __init__(self, capacity: int, observation_size: int, device: str = "cpu:0"):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1; got {capacity}")
        d = observation_size
        self.capacity, self.observation_size, self.device = capacity, d, device
        self.table = torch.zeros((capacity, 2 * d + 3), dtype=torch.float32, device=device)
        self.env_index = np.full(capacity, -1, dtype=np.int64)
        self.size = 0  # rows holding a transition
        self.added = 0  # transitions ever added; the next row is added % capacity
        self._slices = [slice(0, d), slice(d, 2 * d), slice(2 * d, 2 * d + 1), slice(2 * d + 1, 2 * d + 2),
                        slice(2 * d + 2, 2 * d + 3)]
        self._constants: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    def add(self, observation: np.ndarray, action: int, reward: float, next_observation: np.ndarray,
            terminal: bool, env_index: int = 0) -> None:
        """Stores one transition (``next_observation`` is ignored and stored as zeros when ``terminal``)."""
        row = self.added % self.capacity
        d = self.observation_size
        values = np.empty(2 * d + 3, dtype=np.float32)
        values[:d] = observation
        values[d : 2 * d] = 0.0 if terminal else next_observation
        values[2 * d :] = (action, reward, float(terminal))
        self.table[row] = torch.from_numpy(values)
        self.env_index[row] = env_index
        self.added += 1
        self.size = min(self.size + 1, self.capacity)

    def fields(self, rows: torch.Tensor | None = None) -> list[torch.Tensor]:
        """``[observations (n, D), next_observations (n, D), actions (n, 1), rewards (n, 1), terminals (n, 1)]``.

        Of ``rows`` (a slice of ``table``), or of every stored transition, oldest first.
        """
        if rows is None:
            order = (np.arange(self.size) + (self.added - self.size)) % self.capacity
            rows = self.table[torch.from_numpy(order)]
        return [rows[:, s] for s in self._slices]

    def batch(self, indices: np.ndarray | torch.Tensor) -> TorchMiniBatch:
        """The rows at ``indices`` as the ``TorchMiniBatch`` d3rlpy's update takes (intervals 1, no returns-to-go)."""
        idx = torch.as_tensor(indices, dtype=torch.long, device=self.device)
        obs, next_obs, actions, rewards, terminals = self.fields(self.table.index_select(0, idx))
        if len(idx) not in self._constants:  # read-only: no d3rlpy update writes into a batch
            self._constants[len(idx)] = (torch.zeros_like(rewards), torch.ones_like(rewards))
        zeros, ones = self._constants[len(idx)]
        return TorchMiniBatch(
            observations=obs, actions=actions, rewards=rewards, next_observations=next_obs,
            next_actions=zeros,  # DQN-family updates do not read it
            returns_to_go=zeros, terminals=terminals, intervals=ones, device=self.device,
        )

    def sample(self, batch_size: int) -> TorchMiniBatch:
        """A uniform batch (with replacement), indices from numpy's global generator as d3rlpy draws them."""
        return self.batch(torch.from_numpy(np.random.randint(self.size, size=batch_size)))


@dataclass
class OnlineEpisode:
    """One finished training episode."""

    env_index: int
    end_step: int  # total environment step at which it ended
    length: int
    episode_return: float
    terminated: bool


@dataclass
class OnlineRecord:
    """What ``fit_online_fast`` did."""

    steps: int = 0
    grad_steps: int = 0
    episodes: list[OnlineEpisode] = field(default_factory=list)
    loss_sum: float = 0.0
    seconds: float = 0.0  # wall time of the loop, callbacks included
    callback_seconds: float = 0.0
    replay: ReplayTable | None = None  # the replay as training left it


def fit_online_fast(
    algo,  # d3rlpy QLearningAlgoBase with a discrete action space (DoubleDQN, DQN)
    envs,  # gymnasium.vector.SyncVectorEnv (next-step autoreset)
    explorer,  # d3rlpy Explorer, e.g. LinearDecayEpsilonGreedy
    n_steps: int,
    buffer_size: int,
    update_start_step: int = 0,
    reset_seeds: list[int] | None = None,
    compile: bool = False,
    fused_adam: bool = True,
    target_tau: float | None = None,
    callback: Callable[[object, int], None] | None = None,
    show_progress: bool = False,
) -> OnlineRecord:
    """Trains ``algo`` online for ``n_steps`` environment steps (all envs together); see the module docstring.

    Args:
        reset_seeds: One ``reset(seed=...)`` per env for the first episodes; later episodes continue
            each env's own generator (gymnasium's autoreset).
        target_tau: Soft target updates instead of the impl's hard copies: after every gradient step
            ``target <- (1 - tau) * target + tau * online`` with d3rlpy's ``soft_sync`` (as its SAC and
            DDPG impls do), and the hard copy every ``target_update_interval`` steps is switched off.
            ``None`` leaves d3rlpy's DoubleDQN update exactly as it is.
        callback: ``callback(algo, total_step)`` after every environment step (as ``fit_online``'s,
            without the epoch); the time it takes is reported apart.
    """
    from d3rlpy.algos.utility import (
        assert_action_space_with_env,
        build_scalers_with_env,
    )

    single = envs.envs[0]
    assert_action_space_with_env(algo, single)
    build_scalers_with_env(algo, single)
    if algo.observation_scaler or algo.action_scaler or algo.reward_scaler:
        raise ValueError("fit_online_fast does not apply d3rlpy scalers; train with trainer='d3rlpy'")
    if algo.impl is None:
        algo.build_with_env(single)
    impl = algo.impl
    batch_size = algo.config.batch_size
    n_envs = envs.num_envs
    table = ReplayTable(buffer_size, int(np.prod(single.observation_space.shape)), algo._device)
    compiled = CompiledLosses(impl, compile)
    fused = FusedAdam(impl.modules if fused_adam else None)
    soft = _SoftTarget(impl, target_tau)
    record = OnlineRecord()
    bar = tqdm(total=n_steps, disable=not show_progress, desc="DDQN online", unit="step")
    start = time.perf_counter()
    try:
        obs, _ = envs.reset(seed=reset_seeds)
        resetting = np.zeros(n_envs, dtype=bool)  # the env's next step() is gymnasium's autoreset, not a step
        returns, lengths = np.zeros(n_envs), np.zeros(n_envs, dtype=np.int64)
        total_step = 0
        while total_step < n_steps:
            actions = np.asarray(explorer.sample(algo, obs, total_step + 1))
            next_obs, rewards, terminals, truncations, _ = envs.step(actions)
            for i in np.flatnonzero(~resetting):
                if total_step == n_steps:
                    break
                terminal = bool(terminals[i])
                table.add(obs[i], int(actions[i]), float(rewards[i]), next_obs[i], terminal, int(i))
                total_step += 1
                returns[i] += rewards[i]
                lengths[i] += 1
                if terminal or truncations[i]:
                    record.episodes.append(OnlineEpisode(int(i), total_step, int(lengths[i]), float(returns[i]),
                                                         terminal))
                    returns[i], lengths[i] = 0.0, 0
                if total_step > update_start_step and table.size > batch_size:
                    loss = impl.update(table.sample(batch_size), algo.grad_step)
                    soft.step()
                    algo.set_grad_step(algo.grad_step + 1)
                    record.grad_steps += 1
                    record.loss_sum += loss.get("loss", 0.0)
                if callback is not None:
                    t = time.perf_counter()
                    callback(algo, total_step)
                    record.callback_seconds += time.perf_counter() - t
            resetting = np.logical_or(terminals, truncations)
            obs = next_obs
            bar.update(total_step - bar.n)
    finally:
        bar.close()
        soft.remove()
        compiled.remove()
        fused.remove()
    record.steps = total_step
    record.seconds = time.perf_counter() - start
    record.replay = table
    return record


class _SoftTarget:
    """Polyak averaging of the target Q-functions after every update (``tau``); a no-op for ``tau=None``.

    The impl's hard copy (``grad_step % target_update_interval == 0``) is switched off by setting
    the interval past any grad step, except at grad step 0, where the copy of an identical target
    changes nothing but the first step's update, as in stock. ``remove()`` restores the interval.
    """

    def __init__(self, impl, tau: float | None):
        self._impl, self._tau, self._attribute = impl, tau, None
        if tau is None:
            return
        if not 0.0 < tau <= 1.0:
            raise ValueError(f"target_tau must be in (0, 1]; got {tau}")
        self._attribute = _Attribute(impl, "_target_update_interval", 2**62)

    def step(self) -> None:
        if self._tau is not None:
            from d3rlpy.torch_utility import soft_sync

            soft_sync(self._impl.modules.targ_q_funcs, self._impl.modules.q_funcs, self._tau)

    def remove(self) -> None:
        if self._attribute is not None:
            self._attribute.restore()
            self._attribute = None
