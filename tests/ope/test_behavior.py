from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import log_loss
from threadpoolctl import threadpool_limits

from rlformulate.ope.behavior import behavior_probs, fit_behavior_model

E, T, D, A = 400, 50, 3, 3
W_TRUE = np.array([[1.5, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 0.5, 1.0]])
B_TRUE = np.array([0.2, 0.0, -0.3])

ROOT = Path(__file__).resolve().parents[2]


def softmax_behaviour(x):  # (N, D) -> (N, A), the known propensities
    z = np.exp(x @ W_TRUE + B_TRUE)
    return z / z.sum(axis=1, keepdims=True)


def sample_actions(p, rng):
    return (rng.random(len(p))[:, None] > np.cumsum(p, axis=1)).sum(axis=1)


@pytest.fixture(scope="module")
def logged():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(E * T, D)).astype(np.float32)
    p = softmax_behaviour(x)
    return x, sample_actions(p, rng), p, np.repeat(np.arange(E), T)


@pytest.mark.parametrize("kind, tol_mae, tol_loss", [("logistic", 0.02, 0.01), ("hgb", 0.06, 0.04)])
def test_recovers_known_propensities_and_reports_held_out_log_loss(logged, kind, tol_mae, tol_loss):
    x, a, p, ids = logged
    with threadpool_limits(1):
        model = fit_behavior_model(x, a, A, ids, seed=0, kind=kind)
        fresh = np.random.default_rng(1).normal(size=(2000, D)).astype(np.float32)
        assert np.abs(model.action_probs(fresh) - softmax_behaviour(fresh)).mean() < tol_mae
    held = np.isin(ids, model.held_out_episodes)
    assert np.isfinite(model.log_loss)
    # close to the log-loss of the true propensities on the same held-out rows
    assert abs(model.log_loss - log_loss(a[held], p[held], labels=np.arange(A))) < tol_loss


def test_split_is_by_episode(logged):
    x, a, _, ids = logged
    model = fit_behavior_model(x, a, A, ids, seed=3, kind="logistic")
    assert np.intersect1d(model.train_episodes, model.held_out_episodes).size == 0
    assert len(model.train_episodes) + len(model.held_out_episodes) == E
    assert len(model.held_out_episodes) == 0.2 * E


def test_gradient_boosting_fits_a_non_linear_epsilon_greedy_behaviour():
    # mu = 0.1 / 0.9 epsilon-greedy around a = 1[x0 * x1 > 0], which no linear model can express
    rng = np.random.default_rng(2)
    x = rng.normal(size=(10_000, 2)).astype(np.float32)
    greedy = (x[:, 0] * x[:, 1] > 0).astype(int)
    p = np.where(np.arange(2) == greedy[:, None], 0.9, 0.1)
    a = sample_actions(p, rng)
    ids = np.repeat(np.arange(200), 50)
    with threadpool_limits(1):
        hgb = fit_behavior_model(x, a, 2, ids, kind="hgb")
        lin = fit_behavior_model(x, a, 2, ids, kind="logistic")
        err_hgb = np.abs(hgb.logged_action_probs(x, a) - p[np.arange(len(a)), a]).mean()
        err_lin = np.abs(lin.logged_action_probs(x, a) - p[np.arange(len(a)), a]).mean()
    assert err_hgb < 0.08
    assert err_lin > 0.3
    assert hgb.log_loss < lin.log_loss


def test_unseen_action_gets_the_floor_probability(logged):
    x, a, _, ids = logged
    a2 = np.where(a == 2, 1, a)  # action 2 never logged
    model = fit_behavior_model(x, a2, A, ids, kind="logistic", min_prob=1e-3)
    probs = model.action_probs(x[:10])
    assert probs.shape == (10, A)
    assert np.allclose(probs.sum(axis=1), 1.0)
    above = probs[:, :2].min(axis=1) > 1e-3
    assert above.sum() >= 5
    # floored at min_prob, then renormalised: 1e-3 / (1 + 1e-3)
    assert np.allclose(probs[above, 2], 1e-3 / 1.001, rtol=1e-9)


def test_logged_propensity_is_used_as_is_and_model_otherwise(logged):
    x, a, p, ids = logged
    logged_p = p[np.arange(len(a)), a]
    got = behavior_probs(x, a, A, ids, propensity=logged_p)
    assert got.source == "logged" and got.log_loss is None and got.probs is not None
    assert np.array_equal(got.probs, logged_p)
    fitted = behavior_probs(x, a, A, ids, kind="logistic")
    assert fitted.source == "model" and np.isfinite(fitted.log_loss)
    assert np.abs(fitted.probs - logged_p).mean() < 0.02
    with pytest.raises(ValueError, match="row 0"):
        behavior_probs(x, a, A, ids, propensity=np.zeros(len(a)))


def test_cross_fitting_scores_no_row_with_a_model_that_saw_its_episode(logged):
    from rlformulate.ope.behavior import cross_fit_behavior

    x, a, _, ids = logged
    fit = cross_fit_behavior(x, a, A, ids, folds=4, seed=3, kind="logistic")
    assert sorted(set(fit.fold_of_row)) == [0, 1, 2, 3]
    for k, model in enumerate(fit.models):
        scored = np.unique(ids[fit.fold_of_row == k])
        assert np.intersect1d(scored, model.train_episodes).size == 0  # out of fold
        assert np.union1d(scored, model.train_episodes).size == np.unique(ids).size
        rows = fit.fold_of_row == k
        assert np.allclose(fit.probs[rows], model.logged_action_probs(x[rows], a[rows]))
    episodes_fold = {e: set(fit.fold_of_row[ids == e]) for e in np.unique(ids)}
    assert all(len(f) == 1 for f in episodes_fold.values())  # whole episodes per fold
    assert fit.log_loss > 0 and 0 <= fit.calibration_ece < 0.1  # a well-specified model is calibrated


def test_expected_calibration_error_on_known_numbers():
    from rlformulate.ope.behavior import expected_calibration_error

    probs = np.array([[0.9, 0.1]] * 10 + [[0.6, 0.4]] * 10)
    actions = np.array([0] * 9 + [1] + [0] * 3 + [1] * 7)  # 90% right at 0.9; 30% right at 0.6
    assert expected_calibration_error(probs, actions) == pytest.approx(0.5 * 0.0 + 0.5 * 0.3)


def test_the_scikit_learn_floor_has_what_the_behaviour_model_uses():
    """``ope/behavior.py`` uses ``sklearn.frozen`` (1.6) and ``CalibratedClassifierCV(method="temperature")`` (1.8)."""
    import tomllib

    from packaging.requirements import Requirement
    from packaging.version import Version

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = next(Requirement(d).specifier for d in deps if Requirement(d).name == "scikit-learn")
    assert not spec.contains(Version("1.7.2")) and spec.contains(Version("1.8.0"))
    source = (ROOT / "src/rlformulate/ope/behavior.py").read_text()
    assert "sklearn.frozen" in source and 'method="temperature"' in source  # what the floor is for
