"""Randomized prior functions for the batched FQE ensemble (``ope.fqe.prior_scale``).

A bootstrap ensemble resamples episodes, so every member sees nearly the same states, and where the data
does not pin Q down (an action the evaluated policy takes but the logs rarely do) the members extrapolate
alike: their spread measures sampling noise, not extrapolation (docs/results/fqe-trust.md, "A pessimistic
target from the ensemble's spread" and "A more conservative CQL"). Osband, Aslanides & Cassirer 2018
("Randomized Prior Functions for Deep Reinforcement Learning", NeurIPS) give each member a fixed, untrained
random network p_k of its own and train only f_k in

    Q_k(s, a) = f_k(s, a) + beta * p_k(s, a)

Where the data constrains Q, f_k learns to cancel beta * p_k and the members agree; where it does not, each
keeps its own prior and they disagree, so the ensemble's spread (and the interval built on it,
``rlformulate.ope.bootstrap.bootstrap_ensemble_mean``) grows there. FQE's targets use the same sum:
y = r + gamma (1 - terminal) Q_target_k(s', pi(s')), the prior added to the target network as to the online one.

Member k's prior is its Q-network's architecture with fresh weights drawn by PyTorch's default
initialisation under ``torch.manual_seed(PRIOR_SEED_OFFSET + seed_k)`` in a forked RNG, so the global
generator (and so every other draw of the fit) is untouched. After the fit the prior is folded into the
member's d3rlpy ``DiscreteMeanQFunction`` exactly: its encoder then returns ``[h(x), beta * p(x)]`` and its
output layer is ``[W, I]``, so ``fqe.predict_value`` and every Q-model built on the fit see f + beta * p.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

PRIOR_SEED_OFFSET = 10_000


def prior_network(q_values: nn.Module, seed: int) -> nn.Module:
    """A frozen copy of ``q_values`` (a Q-network module) with fresh default-initialised weights from ``seed``."""
    prior = copy.deepcopy(q_values)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(PRIOR_SEED_OFFSET + int(seed))
        for module in prior.modules():
            if module is not prior and hasattr(module, "reset_parameters"):
                module.reset_parameters()
    for p in prior.parameters():
        p.requires_grad_(False)
    return prior.eval()


class _WithPrior(nn.Module):
    """An encoder that also returns beta times the prior's Q-values: x -> [h(x), beta * p(x)]."""

    def __init__(self, encoder: nn.Module, prior: nn.Module, scale: float):
        super().__init__()
        self.encoder, self.prior, self.scale = encoder, prior, float(scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.encoder(x), self.scale * self.prior(x)], dim=-1)


def fold_prior(q_func: nn.Module, prior: nn.Module, scale: float) -> None:
    """Make d3rlpy's ``DiscreteMeanQFunction`` ``q_func`` compute fc(h(x)) + scale * prior(x), in place."""
    fc = q_func._fc
    actions = fc.out_features
    out = nn.Linear(fc.in_features + actions, actions)
    with torch.no_grad():
        out.weight.copy_(torch.cat([fc.weight, torch.eye(actions, dtype=fc.weight.dtype)], dim=1))
        out.bias.copy_(fc.bias)
    q_func._encoder = _WithPrior(q_func._encoder, copy.deepcopy(prior), scale)
    q_func._fc = out
