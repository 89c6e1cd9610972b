"""Coverage of FQE's ensemble interval of the true discounted value, on the stochastic MDP of tests/mdp.py.

On each of N = 20 datasets (60 episodes of the behaviour policy COVERAGE_MU), an ensemble of K = 3 FQE
fits values the table policy COVERAGE_TABLE and ``bootstrap_ensemble_mean`` gives its 90% interval.
The truth is the population value J = sum_s d0(s) V(s), exact by solving the Bellman equation.

Band: coverage >= nominal - 3 binomial SE = 0.9 - 3 * sqrt(0.9 * 0.1 / 20) = 0.70, i.e. at least 14 of
the 20 intervals hold J. An interval must not pass by being huge: its mean width stays below 3 times
that of a normal interval with the estimates' actual spread across the datasets. The band can fail:
the same intervals shrunk to 0.2 of their width around the estimate fall below it.
"""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import FQEConfig
from tests.mdp import COVERAGE_MU, COVERAGE_TABLE, coverage_runs, make_coverage_mdp

N_DATASETS, K, NOMINAL = 20, 3, 0.9
BAND_LOW = NOMINAL - 3 * np.sqrt(NOMINAL * (1 - NOMINAL) / N_DATASETS)  # 0.70


@pytest.fixture(scope="module")
def runs():
    torch.set_num_threads(1)
    cfg = FQEConfig(n_steps=500, n_steps_per_epoch=500, learning_rate=1e-2, batch_size=128,
                    target_update_interval=20, hidden_units=[32])
    mdp = make_coverage_mdp()
    truth = mdp.value(np.eye(mdp.n_actions)[COVERAGE_TABLE])
    return truth, coverage_runs(mdp, COVERAGE_MU, COVERAGE_TABLE, cfg, [K], N_DATASETS, 60, NOMINAL)[K]


def coverage(low: np.ndarray, high: np.ndarray, truth: float) -> float:
    return float(np.mean((low <= truth) & (truth <= high)))


@pytest.mark.slow
def test_ensemble_interval_covers_the_true_value_within_the_band(runs):
    truth, r = runs
    assert truth == pytest.approx(0.8077, abs=1e-4)  # the linear system of the 6 Bellman equations
    assert coverage(r["low"], r["high"], truth) >= BAND_LOW
    assert np.mean(r["high"] - r["low"]) < 3 * 2 * 1.645 * np.std(r["value"], ddof=1)


@pytest.mark.slow
def test_a_too_narrow_interval_falls_below_the_band(runs):
    truth, r = runs
    half = 0.2 * (r["high"] - r["low"]) / 2
    assert coverage(r["value"] - half, r["value"] + half, truth) < BAND_LOW
