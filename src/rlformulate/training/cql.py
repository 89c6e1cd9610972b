"""Offline training with d3rlpy: DiscreteCQL per candidate, through the checked epoch loop."""

from __future__ import annotations

from rlformulate.config.sections import CQLConfig
from rlformulate.training.epochs import (
    EpochLog,
    check_finite,
    encoder_factory,
    fit_epochs,
)


def fit_cql(
    dataset,  # d3rlpy MDPDataset on the candidate's space
    cfg: CQLConfig,
    gamma: float,
    seed: int,
    logger_adapter=None,
    show_progress: bool = False,
    label: str = "cql",
):
    """Train d3rlpy DiscreteCQL. Returns the trained algorithm."""
    import d3rlpy

    d3rlpy.seed(seed)
    algo = d3rlpy.algos.DiscreteCQLConfig(
        learning_rate=cfg.learning_rate,
        batch_size=cfg.batch_size,
        gamma=gamma,
        alpha=cfg.alpha,
        target_update_interval=cfg.target_update_interval,
        encoder_factory=encoder_factory(cfg.hidden_units),
    ).create(device="cpu:0")
    return continue_cql(algo, dataset, cfg, logger_adapter, show_progress, label)


def continue_cql(
    algo,  # a d3rlpy DiscreteCQL, new (fit_cql) or loaded from its checkpoint (d3rlpy.load_learnable)
    dataset,  # d3rlpy MDPDataset on the candidate's space
    cfg: CQLConfig,
    logger_adapter=None,
    show_progress: bool = False,
    label: str = "cql",
):
    """Train ``algo`` ``cfg.n_steps`` more steps, from the weights and optimizer state it has. Returns it.

    A loaded checkpoint keeps its networks and Adam's moments (d3rlpy saves both); the caller sets
    ``algo.set_grad_step`` to the steps already trained, so that target-network copies stay on their period.
    """
    import d3rlpy

    logger_adapter = logger_adapter or d3rlpy.logging.NoopAdapterFactory()
    log = EpochLog(label, cfg.n_steps // cfg.n_steps_per_epoch, cfg.n_steps_per_epoch)
    for epoch, metrics in fit_epochs(
        algo, dataset, cfg,
        experiment_name="cql",
        with_timestamp=False,
        logger_adapter=logger_adapter,
        show_progress=show_progress,
        save_interval=10**9,
    ):
        check_finite("CQL", epoch, metrics)
        log(epoch, metrics)
    return algo
