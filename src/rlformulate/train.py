"""Offline training with d3rlpy: DiscreteCQL per candidate, DiscreteFQE on the union space.

Training runs through d3rlpy's ``fitter`` so every epoch's metrics can be checked: a non-finite
loss stops the candidate with ``TrainingDiverged`` instead of producing a NaN policy. With
``trainer: fast`` (the default) the same epochs run through ``rlformulate.fast.fast_fitter``:
d3rlpy's own updates and logger, with batches sampled from tensors (docs/performance.md).
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from rlformulate.config.sections import CQLConfig, FQEConfig
from rlformulate.ope.convergence import fqe_convergence

LOG = logging.getLogger("rlformulate")


def quiet_d3rlpy_logs() -> None:
    """Silence d3rlpy's per-epoch structlog lines; rlformulate logs its own epoch summaries."""
    import d3rlpy  # noqa: F401  (d3rlpy configures structlog on import; override it after)
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


class _EpochLog:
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


def _check_finite(what: str, epoch: int, metrics: dict[str, float]) -> None:
    bad = {k: v for k, v in metrics.items() if not math.isfinite(v)}
    if bad:
        raise TrainingDiverged(
            f"{what} diverged at epoch {epoch}: non-finite {bad}. Lower the learning rate "
            f"or check the rewards' scale."
        )


def _epochs(algo, dataset, cfg: CQLConfig | FQEConfig, **fitter_kwargs):
    """Epoch iterator of d3rlpy's ``fitter`` (``trainer='d3rlpy'``) or of the fast path (``'fast'``)."""
    fitter_kwargs.update(n_steps=cfg.n_steps, n_steps_per_epoch=cfg.n_steps_per_epoch)
    if cfg.trainer == "fast":
        from rlformulate.fast import fast_fitter

        return fast_fitter(algo, dataset, compile=cfg.compiled, **fitter_kwargs)
    return algo.fitter(dataset, **fitter_kwargs)


def _encoder(hidden_units: list[int]):
    from d3rlpy.models.encoders import VectorEncoderFactory

    return VectorEncoderFactory(hidden_units=list(hidden_units), activation="relu")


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
        encoder_factory=_encoder(cfg.hidden_units),
    ).create(device="cpu:0")
    logger_adapter = logger_adapter or d3rlpy.logging.NoopAdapterFactory()
    log = _EpochLog(label, cfg.n_steps // cfg.n_steps_per_epoch, cfg.n_steps_per_epoch)
    for epoch, metrics in _epochs(
        algo, dataset, cfg,
        experiment_name="cql",
        with_timestamp=False,
        logger_adapter=logger_adapter,
        show_progress=show_progress,
        save_interval=10**9,
    ):
        _check_finite("CQL", epoch, metrics)
        log(epoch, metrics)
    return algo


def fit_fqe(
    policy,  # ProjectedPolicy over the union space
    dataset,  # d3rlpy MDPDataset on the union space
    cfg: FQEConfig,
    gamma: float,
    seed: int,
    initial_observations: np.ndarray,  # (n0, D_union)
    logger_adapter=None,
    show_progress: bool = False,
    label: str = "fqe",
):
    """Fit d3rlpy DiscreteFQE for ``policy``. Returns (fqe, per-epoch mean initial-state values).

    A stochastic ``policy`` (one with ``target_action_probs``, such as the random baseline) is
    evaluated with the expected target sum_a pi(a|s') Q(s', a) (``rlformulate.expected_fqe``).
    """
    import d3rlpy
    from d3rlpy.ope import DiscreteFQE
    from d3rlpy.ope import FQEConfig as D3FQEConfig

    from rlformulate.expected_fqe import ExpectedDiscreteFQE, StochasticTarget, is_stochastic

    d3rlpy.seed(seed)
    stochastic = is_stochastic(policy)
    fqe = (ExpectedDiscreteFQE if stochastic else DiscreteFQE)(
        algo=StochasticTarget(policy) if stochastic else policy,
        config=D3FQEConfig(
            learning_rate=cfg.learning_rate,
            batch_size=cfg.batch_size,
            gamma=gamma,
            target_update_interval=cfg.target_update_interval,
            encoder_factory=_encoder(cfg.hidden_units),
        ),
        device="cpu:0",
    )
    logger_adapter = logger_adapter or d3rlpy.logging.NoopAdapterFactory()
    curve: list[float] = []
    log = _EpochLog(label, cfg.n_steps // cfg.n_steps_per_epoch, cfg.n_steps_per_epoch)
    for epoch, metrics in _epochs(
        fqe, dataset, cfg,
        experiment_name="fqe",
        with_timestamp=False,
        logger_adapter=logger_adapter,
        show_progress=show_progress,
        save_interval=10**9,
    ):
        _check_finite("FQE", epoch, metrics)
        curve.append(float(initial_state_values(fqe, initial_observations, policy).mean()))
        log(epoch, metrics, f", mean V(s0)={curve[-1]:.2f}")
    return fqe, curve


def bootstrap_episode_rows(episodes: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rows of a bootstrap resample of whole episodes (drawn with replacement), episode after episode, (N',)."""
    ids, first, counts = np.unique(episodes, return_index=True, return_counts=True)
    order = np.argsort(episodes, kind="stable")  # rows grouped by episode, in their logged order
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    chosen = rng.integers(0, len(ids), size=len(ids))
    return np.concatenate([order[starts[i]:starts[i] + counts[i]] for i in chosen])


def fit_fqe_ensemble(policy, observations: np.ndarray, dataset, rewards: np.ndarray, cfg: FQEConfig, gamma: float,
                     seed: int, initial_observations: np.ndarray, **fit_kwargs):
    """``cfg.ensemble`` FQE fits; returns (first fit, its curve, V(s0) of every fit (K, n0)).

    With ``ensemble: 1``, one fit on all the data. With K > 1, fit k learns from a bootstrap resample
    of the episodes with seed ``seed + k``, so the spread of the K fits holds FQE's fitting and
    data error (``rlformulate.ope.bootstrap.bootstrap_ensemble_mean`` combines them).
    """
    import dataclasses

    from rlformulate.data import to_mdp_dataset

    if cfg.ensemble == 1:
        fqe, curve = fit_fqe(policy, to_mdp_dataset(observations, dataset, rewards), cfg, gamma, seed,
                             initial_observations, **fit_kwargs)
        return fqe, curve, initial_state_values(fqe, initial_observations, policy)[None, :]
    episodes = dataset.frame[dataset.schema.episode].to_numpy()
    fits, values = [], []
    for k in range(cfg.ensemble):
        rows = bootstrap_episode_rows(episodes, np.random.default_rng([seed, k]))
        sub = dataclasses.replace(dataset, frame=dataset.frame.iloc[rows].reset_index(drop=True))
        kwargs = fit_kwargs if k == 0 else {**fit_kwargs, "logger_adapter": None}  # fit 0's curve is logged
        label = f"{fit_kwargs.get('label', 'fqe')} [{k + 1}/{cfg.ensemble}]"
        fqe, curve = fit_fqe(policy, to_mdp_dataset(observations[rows], sub, rewards[rows]), cfg, gamma, seed + k,
                             initial_observations, **{**kwargs, "label": label})
        fits.append((fqe, curve))
        values.append(initial_state_values(fqe, initial_observations, policy))
    return fits[0][0], fits[0][1], np.stack(values)


def initial_state_values(fqe, observations: np.ndarray, policy=None) -> np.ndarray:
    """V(s0) = Q(s0, pi(s0)) for each initial state, shape (n0,); sum_a pi(a|s0) Q(s0, a) for a stochastic policy."""
    from rlformulate.expected_fqe import expected_values, is_stochastic

    if policy is not None and is_stochastic(policy):
        return expected_values(fqe, policy, observations)
    obs = np.asarray(observations, dtype=np.float32)
    actions = fqe.predict(obs)
    return np.asarray(fqe.predict_value(obs, actions), dtype=np.float64).reshape(-1)


def check_convergence(curve: list[float], cfg: FQEConfig, label: str) -> dict:
    """FQE's convergence (``rlformulate.ope.convergence``) under ``cfg``'s window and tolerance; warns when not."""
    result = fqe_convergence(curve, cfg.convergence_window, cfg.convergence_tolerance)
    if result["converged"] is False:
        LOG.warning("%s: FQE has not converged: mean V(s0) moved %.1f%% over the last %d epochs (tolerance %.1f%%); "
                    "give it more steps (ope.fqe.n_steps)", label, 100 * result["drift"], cfg.convergence_window,
                    100 * cfg.convergence_tolerance)
    return result


def convergence_metrics(result: dict, prefix: str = "fqe") -> dict[str, float]:
    """``{prefix}.drift`` and ``{prefix}.converged`` (1/0) for MLflow; empty when it cannot be told."""
    if result["converged"] is None:
        return {}
    return {f"{prefix}.drift": result["drift"], f"{prefix}.converged": float(result["converged"])}
