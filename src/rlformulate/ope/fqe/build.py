"""An unfitted d3rlpy DiscreteFQE from our settings: what a sequential fit and a batched ensemble member start from."""

from __future__ import annotations

from rlformulate.config.sections import FQEConfig
from rlformulate.training.epochs import encoder_factory


def make_fqe(policy, cfg: FQEConfig, gamma: float):
    """An unfitted d3rlpy DiscreteFQE for ``policy`` under ``cfg`` (the expected-target one for a stochastic policy)."""
    from d3rlpy.ope import DiscreteFQE
    from d3rlpy.ope import FQEConfig as D3FQEConfig

    from rlformulate.ope.fqe.expected import (
        ExpectedDiscreteFQE,
        StochasticTarget,
        is_stochastic,
    )

    stochastic = is_stochastic(policy)
    return (ExpectedDiscreteFQE if stochastic else DiscreteFQE)(
        algo=StochasticTarget(policy) if stochastic else policy,
        config=D3FQEConfig(
            learning_rate=cfg.learning_rate,
            batch_size=cfg.batch_size,
            gamma=gamma,
            target_update_interval=cfg.target_update_interval,
            encoder_factory=encoder_factory(cfg.hidden_units),
        ),
        device="cpu:0",
    )
