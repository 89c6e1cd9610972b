"""An unfitted d3rlpy DiscreteFQE from our settings: what a sequential fit and a batched ensemble member start from."""

from __future__ import annotations

from rlformulate.config.sections import FQEConfig
from rlformulate.training.epochs import encoder_factory


def make_fqe(policy, cfg: FQEConfig, gamma: float):
    """An unfitted DiscreteFQE for ``policy`` under ``cfg``: d3rlpy's, extended by ``rlformulate.ope.fqe.regression``.

    A stochastic policy gets the expected target; ``cfg.loss``, ``cfg.target_tau``, ``cfg.weight_decay`` and
    ``cfg.layer_norm`` choose the regression loss, soft target updates, the Adam L2 penalty and LayerNorm, and
    ``cfg.lr_schedule`` the learning rate's schedule (the defaults are d3rlpy's FQE).
    """
    from d3rlpy.ope import FQEConfig as D3FQEConfig
    from d3rlpy.optimizers import AdamFactory, CosineAnnealingLRFactory

    from rlformulate.ope.fqe.expected import StochasticTarget, is_stochastic
    from rlformulate.ope.fqe.regression import TunedDiscreteFQE

    return TunedDiscreteFQE(
        algo=StochasticTarget(policy) if is_stochastic(policy) else policy,
        config=D3FQEConfig(
            learning_rate=cfg.learning_rate,
            batch_size=cfg.batch_size,
            gamma=gamma,
            target_update_interval=1 if cfg.target_tau is not None else cfg.target_update_interval,
            encoder_factory=encoder_factory(cfg.hidden_units, cfg.layer_norm),
            optim_factory=AdamFactory(weight_decay=cfg.weight_decay, lr_scheduler_factory=(
                CosineAnnealingLRFactory(T_max=cfg.n_steps) if cfg.lr_schedule == "cosine" else None)),
        ),
        device="cpu:0",
        loss=cfg.loss,
        tau=cfg.target_tau,
    )
