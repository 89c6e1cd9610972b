"""FQE's regression and target sync as options: squared loss instead of Huber, soft target updates.

d3rlpy's ``DiscreteFQEImpl`` fits ``Q(s, a)`` to ``y = r + gamma (1 - terminal) Q_target(s', pi(s'))``
with the **Huber loss** (beta 1; ``DiscreteMeanQFunctionForwarder.compute_error``), the DQN habit.
FQE as defined (Le, Voloshin & Yue 2019, *Batch Policy Learning under Constraints*, Algorithm 3;
Duan, Jia & Wang 2020, *Minimax-Optimal Off-Policy Evaluation with Linear Function Approximation*)
is least-squares regression: the minimiser of E[(Q(s, a) - y)^2] is E[y | s, a], so each round
applies the Bellman operator T^pi and the fixed point is Q^pi. The Huber minimiser is not the
conditional mean once |y - Q| exceeds beta: it is pulled toward the conditional *median* (Huber
1964, *Robust Estimation of a Location Parameter*). In Lunar Lander a crash is a single -100
reward (a landing +100, a leg contact +10) against per-step rewards of a few units, so those
rare, large targets are down-weighted and the fixed point moves away from Q^pi. Measured on the
quick Lunar Lander data (docs/results/fqe-trust.md, "Where the bias comes from"), the squared loss
raises every value, so Huber damps FQE's bias there rather than causing it: the option exists so
that FQE can be run as defined, not as a fix.

``loss: squared`` fits the mean (0.5 (Q - y)^2, whose gradient is Huber's inside |Q - y| < 1).
``target_tau``: Polyak averaging of the target network after every step (Lillicrap et al. 2016,
*Continuous control with deep reinforcement learning*) instead of a hard copy every
``target_update_interval`` steps; it changes the path to the fixed point, not the fixed point.

``TunedDiscreteFQEImpl`` extends d3rlpy's impl (through the expected-target one, which keeps
d3rlpy's target for a deterministic policy) by ``compute_loss`` and ``update_target`` only.
"""

from __future__ import annotations

import torch
from d3rlpy.ope import DiscreteFQE
from d3rlpy.torch_utility import soft_sync

from rlformulate.ope.fqe.expected import ExpectedDiscreteFQEImpl


class TunedDiscreteFQEImpl(ExpectedDiscreteFQEImpl):
    _loss: str = "huber"
    _tau: float | None = None

    def compute_loss(self, batch, q_tpn: torch.Tensor) -> torch.Tensor:
        if self._loss == "huber":
            return super().compute_loss(batch, q_tpn)
        forwarder = self._q_func_forwarder
        q = forwarder.compute_expected_q(batch.observations)  # (B, A)
        value = q.gather(1, batch.actions.long().view(-1, 1))  # (B, 1)
        y = batch.rewards + (self._gamma ** batch.intervals) * q_tpn * (1 - batch.terminals)
        return (0.5 * (value - y) ** 2).mean()

    def update_target(self) -> None:
        if self._tau is None:
            return super().update_target()
        for targ, q in zip(self._modules.targ_q_funcs, self._modules.q_funcs):
            soft_sync(targ, q, self._tau)


class TunedDiscreteFQE(DiscreteFQE):
    """d3rlpy's DiscreteFQE with the expected target, a chosen loss and optional soft target updates.

    With ``tau`` set, build it with ``target_update_interval=1`` so ``update_target`` runs every step.
    """

    def __init__(self, *args, loss: str = "huber", tau: float | None = None, **kwargs):
        if loss not in ("huber", "squared"):
            raise ValueError(f"FQE loss {loss!r}: expected 'huber' or 'squared'")
        super().__init__(*args, **kwargs)
        self._fqe_loss, self._fqe_tau = loss, tau

    def inner_create_impl(self, observation_shape, action_size: int) -> None:
        super().inner_create_impl(observation_shape, action_size)
        self._impl.__class__ = TunedDiscreteFQEImpl  # adds no modules: only the loss and the target sync differ
        self._impl._loss, self._impl._tau = self._fqe_loss, self._fqe_tau
