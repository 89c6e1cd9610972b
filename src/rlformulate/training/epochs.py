"""The epoch loop every d3rlpy fit here shares: d3rlpy's ``fitter`` or the fast path, checked each epoch.

Training runs through d3rlpy's ``fitter`` so every epoch's metrics can be checked: a non-finite
loss stops the fit with ``TrainingDiverged`` instead of producing a NaN policy. With
``trainer: fast`` (the default) the same epochs run through ``rlformulate.training.fast.fast_fitter``:
d3rlpy's own updates and logger, with batches sampled from tensors (docs/performance.md).
CQL (``rlformulate.training.cql``) and FQE (``rlformulate.ope.fqe``) both fit through it.
"""

from __future__ import annotations

import logging
import math
import time

from rlformulate.config.sections import CQLConfig, FQEConfig

LOG = logging.getLogger("rlformulate")


def quiet_d3rlpy_logs() -> None:
    """Silence d3rlpy's per-epoch structlog lines; rlformulate logs its own epoch summaries."""
    import d3rlpy  # noqa: F401  (d3rlpy configures structlog on import; override it after)
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


class EpochLog:
    """One line per epoch: what, epoch i/n, main loss, steps/s."""

    def __init__(self, label: str, n_epochs: int, steps_per_epoch: int):
        self.label, self.n_epochs, self.steps = label, n_epochs, steps_per_epoch
        self.t = time.perf_counter()

    def __call__(self, epoch: int, metrics: dict, extra: str = "") -> None:
        now = time.perf_counter()
        rate = self.steps / max(now - self.t, 1e-9)
        self.t = now
        LOG.info("%s epoch %d/%d: loss=%.4g, %.0f steps/s%s", self.label, epoch, self.n_epochs,
                 metrics.get("loss", float("nan")), rate, extra)


class TrainingDiverged(FloatingPointError):
    """A loss became NaN or infinite."""


def check_finite(what: str, epoch: int, metrics: dict[str, float]) -> None:
    bad = {k: v for k, v in metrics.items() if not math.isfinite(v)}
    if bad:
        raise TrainingDiverged(
            f"{what} diverged at epoch {epoch}: non-finite {bad}. Lower the learning rate "
            f"or check the rewards' scale."
        )


def fit_epochs(algo, dataset, cfg: CQLConfig | FQEConfig, **fitter_kwargs):
    """Epoch iterator of d3rlpy's ``fitter`` (``trainer='d3rlpy'``) or of the fast path (``'fast'``)."""
    fitter_kwargs.update(n_steps=cfg.n_steps, n_steps_per_epoch=cfg.n_steps_per_epoch)
    if cfg.trainer == "fast":
        from rlformulate.training.fast import fast_fitter

        return fast_fitter(algo, dataset, compile=cfg.compiled, **fitter_kwargs)
    return algo.fitter(dataset, **fitter_kwargs)


def encoder_factory(hidden_units: list[int], layer_norm: bool = False):
    from d3rlpy.models.encoders import VectorEncoderFactory

    return VectorEncoderFactory(hidden_units=list(hidden_units), activation="relu", use_layer_norm=layer_norm)
