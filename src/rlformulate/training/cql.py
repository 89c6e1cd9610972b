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
