"""Uniform transition batches as torch tensors, with d3rlpy's ``BasicTransitionPicker`` semantics.

d3rlpy's ``ReplayBuffer.sample_transition_batch`` builds every batch one transition at a time in
Python and then copies numpy arrays into torch (FACTS.md: about 1.2 ms of a 4–5 ms step). This
module lays the dataset's transitions out once, as one preallocated tensor in d3rlpy's own
transition order (a row = observation, next observation, action, next action, reward, terminal),
and gathers a batch with a single ``index_select``; the batch's fields are column views of it.

What a transition is, exactly as in d3rlpy 2.8.1 (``dataset/components.py``,
``dataset/transition_pickers.py``):

- an episode of ``size`` steps has ``size`` transitions if it terminated and ``size - 1`` if it
  ended in a timeout (its last step has no known next observation, so it is dropped);
- transition ``i`` has ``observation = obs[i]``, ``action = act[i]``, ``reward = rew[i]``,
  ``next_observation = obs[i + 1]``, ``next_action = act[i + 1]`` and ``terminal = 0``, except the
  last transition of a terminated episode: ``next_observation = zeros``, ``next_action = zeros``,
  ``terminal = 1``;
- ``interval = 1``; ``returns_to_go`` is zeros (DiscreteCQL and DiscreteFQE do not use it).

Indices come from ``np.random.randint(n_transitions, size=...)`` on numpy's global generator, the
stream d3rlpy draws from one transition at a time (``d3rlpy.seed`` seeds it; one call of shape
``(steps, batch_size)`` yields the same numbers as ``steps * batch_size`` scalar calls), and the
transitions are numbered in the replay buffer's order. So, from the same seed, a batch here holds
the very transitions stock ``fit`` would have sampled.
"""

from __future__ import annotations

import numpy as np
import torch
from d3rlpy.dataset import BasicTransitionPicker, ReplayBufferBase
from d3rlpy.torch_utility import TorchMiniBatch


class UnsupportedDataset(ValueError):
    """The dataset uses a d3rlpy feature the fast sampler does not reproduce."""


class TransitionSampler:
    """All transitions of a d3rlpy replay buffer as one tensor; ``sample(batch_size)`` -> ``TorchMiniBatch``.

    Memory: ``N * (2 * D + 2 * A + 2) * 4`` bytes (observations are stored twice, current and next;
    ``A`` is the action width, 1 for discrete actions).
    """

    def __init__(
        self,
        dataset: ReplayBufferBase,
        device: str = "cpu:0",
        observation_scaler=None,  # d3rlpy ObservationScaler, applied per batch as TorchMiniBatch.from_batch does
        action_scaler=None,
        reward_scaler=None,
    ):
        if type(dataset.transition_picker) is not BasicTransitionPicker:
            raise UnsupportedDataset(
                f"the fast sampler reproduces d3rlpy's BasicTransitionPicker only, not "
                f"{type(dataset.transition_picker).__name__}; train with trainer='d3rlpy'"
            )
        obs, next_obs, act, next_act, rew, term = [], [], [], [], [], []
        for ep in dataset.episodes:
            if not isinstance(ep.observations, np.ndarray):
                raise UnsupportedDataset("tuple observations are not supported; train with trainer='d3rlpy'")
            n = ep.transition_count  # size if terminated else size - 1
            o = np.asarray(ep.observations, dtype=np.float32)
            a = np.asarray(ep.actions, dtype=np.float32).reshape(ep.size(), -1)
            nxt_o, nxt_a = o[1 : n + 1], a[1 : n + 1]
            t = np.zeros((n, 1), dtype=np.float32)
            if ep.terminated and n > 0:  # last transition: zero next observation and action, terminal 1
                nxt_o = np.concatenate([nxt_o, np.zeros_like(o[:1])])
                nxt_a = np.concatenate([nxt_a, np.zeros_like(a[:1])])
                t[-1] = 1.0
            obs.append(o[:n]), next_obs.append(nxt_o), act.append(a[:n]), next_act.append(nxt_a)
            rew.append(np.asarray(ep.rewards, dtype=np.float32).reshape(ep.size(), -1)[:n]), term.append(t)
        self.n_transitions = int(sum(len(t) for t in term))
        if self.n_transitions != dataset.transition_count:  # our layout must be the buffer's, one to one
            raise UnsupportedDataset(
                f"the replay buffer holds {dataset.transition_count} transitions but its episodes give "
                f"{self.n_transitions}; train with trainer='d3rlpy'"
            )
        self.device = device
        columns = [np.concatenate(parts) for parts in (obs, next_obs, act, next_act, rew, term)]
        widths = [c.shape[1] for c in columns]
        self.table = torch.from_numpy(np.concatenate(columns, axis=1)).to(device)  # (N, 2D + 2A + 2)
        self._slices = [slice(a, b) for a, b in zip(np.cumsum([0] + widths[:-1]), np.cumsum(widths))]
        # the full-table views: (N, D), (N, D), (N, A) float32 as d3rlpy's batches carry actions, (N, A), (N, 1), (N, 1)
        (self.observations, self.next_observations, self.actions, self.next_actions, self.rewards,
         self.terminals) = self._fields(self.table)
        self._scalers = (observation_scaler, action_scaler, reward_scaler)
        self._constants: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    @classmethod
    def for_algo(cls, algo, dataset: ReplayBufferBase) -> TransitionSampler:
        """A sampler using the algorithm's device and its (built) scalers."""
        return cls(dataset, algo._device, algo.observation_scaler, algo.action_scaler, algo.reward_scaler)

    def scaled_next_observations(self) -> torch.Tensor:
        """Every transition's next observation, (N, D), as the algorithm sees it (observation scaler applied)."""
        scaler = self._scalers[0]
        return scaler.transform(self.next_observations) if scaler else self.next_observations

    def _fields(self, rows: torch.Tensor) -> list[torch.Tensor]:
        return [rows[:, s] for s in self._slices]

    def draw_indices(self, *shape: int) -> torch.Tensor:
        """Uniform transition indices of the given shape, from numpy's global generator (d3rlpy's stream).

        ``draw_indices(steps, batch_size)`` draws a whole epoch at once: row ``i`` is step ``i``'s batch.
        """
        return torch.from_numpy(np.random.randint(self.n_transitions, size=shape)).to(self.device)

    def batch(self, indices: np.ndarray | torch.Tensor) -> TorchMiniBatch:
        """The transitions at ``indices`` as a ``TorchMiniBatch``, as ``TorchMiniBatch.from_batch`` builds it."""
        idx = torch.as_tensor(indices, dtype=torch.long, device=self.device)
        obs, next_obs, actions, next_actions, rewards, terminals = self._fields(self.table.index_select(0, idx))
        if len(idx) not in self._constants:  # read-only: no d3rlpy update writes into a batch
            self._constants[len(idx)] = (torch.zeros_like(rewards), torch.ones_like(rewards))
        zeros, ones = self._constants[len(idx)]
        obs_scaler, act_scaler, rew_scaler = self._scalers
        if obs_scaler:
            obs, next_obs = obs_scaler.transform(obs), obs_scaler.transform(next_obs)
        if act_scaler:
            actions, next_actions = act_scaler.transform(actions), act_scaler.transform(next_actions)
        if rew_scaler:
            rewards = rew_scaler.transform(rewards)
        return TorchMiniBatch(
            observations=obs,
            actions=actions,
            rewards=rewards,
            next_observations=next_obs,
            next_actions=next_actions,
            returns_to_go=zeros,
            terminals=terminals,
            intervals=ones,
            device=self.device,
        )

    def sample(self, batch_size: int) -> TorchMiniBatch:
        return self.batch(self.draw_indices(batch_size))
