"""Fitting FQE with d3rlpy: DiscreteFQE on the union space, one fit or a bootstrap ensemble, and V(s0).

The fits run through the same checked epoch loop as CQL (``rlformulate.training.epochs``). A
stochastic target policy is fitted with the expected target (``rlformulate.ope.fqe.expected``).
"""

from __future__ import annotations

import numpy as np

from rlformulate.config.sections import FQEConfig
from rlformulate.ope.bootstrap import bootstrap_episode_rows
from rlformulate.ope.fqe.build import make_fqe
from rlformulate.training.epochs import EpochLog, check_finite, fit_epochs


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
    evaluated with the expected target sum_a pi(a|s') Q(s', a) (``rlformulate.ope.fqe.expected``).
    """
    import d3rlpy

    d3rlpy.seed(seed)
    fqe = make_fqe(policy, cfg, gamma)
    logger_adapter = logger_adapter or d3rlpy.logging.NoopAdapterFactory()
    curve: list[float] = []
    log = EpochLog(label, cfg.n_steps // cfg.n_steps_per_epoch, cfg.n_steps_per_epoch)
    for epoch, metrics in fit_epochs(
        fqe, dataset, cfg,
        experiment_name="fqe",
        with_timestamp=False,
        logger_adapter=logger_adapter,
        show_progress=show_progress,
        save_interval=10**9,
    ):
        check_finite("FQE", epoch, metrics)
        curve.append(float(initial_state_values(fqe, initial_observations, policy).mean()))
        log(epoch, metrics, f", mean V(s0)={curve[-1]:.2f}")
    return fqe, curve


def fit_fqe_ensemble(policy, observations: np.ndarray, dataset, rewards: np.ndarray, cfg: FQEConfig, gamma: float,
                     seed: int, initial_observations: np.ndarray, clusters: np.ndarray | None = None, **fit_kwargs):
    """``cfg.ensemble`` FQE fits; returns (first fit, its curve, V(s0) of every fit (K, n0)).

    With ``ensemble: 1``, one fit on all the data. With K > 1, fit k learns from a bootstrap resample
    of the episodes with seed ``seed + k`` (of whole clusters of episodes when ``clusters``, each row's
    cluster label (N,), is given: ``ope.bootstrap.cluster``, e.g. the participant), so the spread of
    the K fits holds FQE's fitting and data error (``rlformulate.ope.bootstrap.bootstrap_ensemble_mean``
    combines them). The K fits
    train together in one batched model (``ensemble_mode: batched``, ``rlformulate.ope.fqe.batched``)
    or one after another (``sequential``); the two agree to float rounding.
    """
    import dataclasses

    from rlformulate.data.table import to_mdp_dataset

    if cfg.ensemble == 1:
        fqe, curve = fit_fqe(policy, to_mdp_dataset(observations, dataset, rewards), cfg, gamma, seed,
                             initial_observations, **fit_kwargs)
        return fqe, curve, initial_state_values(fqe, initial_observations, policy)[None, :]
    units = dataset.frame[dataset.schema.episode].to_numpy() if clusters is None else np.asarray(clusters)
    resamples, seeds = [], []
    for k in range(cfg.ensemble):
        rows = bootstrap_episode_rows(units, np.random.default_rng([seed, k]))
        sub = dataclasses.replace(dataset, frame=dataset.frame.iloc[rows].reset_index(drop=True))
        resamples.append(to_mdp_dataset(observations[rows], sub, rewards[rows]))
        seeds.append(seed + k)
    if cfg.ensemble_mode == "batched":
        from rlformulate.ope.fqe.batched import fit_fqe_batched

        fqes, curves = fit_fqe_batched(policy, resamples, cfg, gamma, seeds, initial_observations, **fit_kwargs)
        values = [initial_state_values(f, initial_observations, policy) for f in fqes]
        return fqes[0], [float(v) for v in curves[0]], np.stack(values)
    fits, values = [], []
    for k in range(cfg.ensemble):
        kwargs = fit_kwargs if k == 0 else {**fit_kwargs, "logger_adapter": None}  # fit 0's curve is logged
        label = f"{fit_kwargs.get('label', 'fqe')} [{k + 1}/{cfg.ensemble}]"
        fqe, curve = fit_fqe(policy, resamples[k], cfg, gamma, seeds[k], initial_observations,
                             **{**kwargs, "label": label})
        fits.append((fqe, curve))
        values.append(initial_state_values(fqe, initial_observations, policy))
    return fits[0][0], fits[0][1], np.stack(values)


def initial_state_values(fqe, observations: np.ndarray, policy=None) -> np.ndarray:
    """V(s0) = Q(s0, pi(s0)) for each initial state, shape (n0,); sum_a pi(a|s0) Q(s0, a) for a stochastic policy."""
    from rlformulate.ope.fqe.expected import expected_values, is_stochastic

    if policy is not None and is_stochastic(policy):
        return expected_values(fqe, policy, observations)
    obs = np.asarray(observations, dtype=np.float32)
    actions = fqe.predict(obs)
    return np.asarray(fqe.predict_value(obs, actions), dtype=np.float64).reshape(-1)
