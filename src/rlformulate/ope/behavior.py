"""Behaviour-policy probabilities mu(a_t | s_t) of the logged actions.

Importance sampling needs mu of every logged action. A source that logged its propensity
(the table's ``propensity`` column) is used as is. Otherwise a probabilistic classifier of the
action given the observation is fitted, and scored out of sample: :func:`cross_fit_behavior`
splits the episodes into k folds and scores each fold's rows with a model fitted on the other
folds, so no row's propensity comes from a model that saw its episode (cross-fitting, as in
double machine learning). It reports the out-of-fold log-loss and the calibration (expected
calibration error) so a reader can judge the propensities the estimates rest on.
:func:`fit_behavior_model` is one such fit with a held-out split.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True, eq=False)
class BehaviorModel:
    """A fitted classifier as a behaviour policy: ``action_probs(obs (N, D)) -> (N, A)``.

    Probabilities are floored at ``min_prob`` and renormalised, which bounds every importance
    ratio pi / mu by 1 / min_prob.
    """

    classifier: object  # fitted scikit-learn classifier with predict_proba
    action_size: int
    min_prob: float
    log_loss: float  # held-out log-loss (nats per step) of action_probs on held_out_episodes
    train_episodes: np.ndarray  # (E_train,) episode labels used for fitting (and calibration)
    held_out_episodes: np.ndarray  # (E_held_out,) episode labels used only for log_loss

    def action_probs(self, observations: np.ndarray) -> np.ndarray:  # (N, D) -> (N, A)
        raw = self.classifier.predict_proba(np.asarray(observations, dtype=np.float32))
        probs = np.zeros((len(raw), self.action_size))
        probs[:, np.asarray(self.classifier.classes_, dtype=np.int64)] = raw
        probs = np.maximum(probs, self.min_prob)
        return probs / probs.sum(axis=1, keepdims=True)

    def logged_action_probs(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:  # (N,)
        a = np.asarray(actions, dtype=np.int64).reshape(-1)
        return self.action_probs(observations)[np.arange(len(a)), a]


def _split_episodes(labels: np.ndarray, fraction: float, rng: np.random.Generator):
    """Partition episode labels: (rest, held), ``held`` about ``fraction`` of them, at least one."""
    perm = rng.permutation(labels)
    k = min(max(1, round(fraction * len(perm))), len(perm) - 1)
    return np.sort(perm[k:]), np.sort(perm[:k])


def _classifier(kind: str, seed: int):
    if kind == "logistic":
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        return make_pipeline(StandardScaler(), LogisticRegression(max_iter=500))
    if kind == "hgb":
        from sklearn.ensemble import HistGradientBoostingClassifier

        return HistGradientBoostingClassifier(max_iter=300, learning_rate=0.1, min_samples_leaf=50,
                                              early_stopping=True, n_iter_no_change=10, random_state=seed)
    raise ValueError(f"behaviour model kind must be 'logistic' or 'hgb', got {kind!r}")


def fit_behavior_model(
    observations: np.ndarray,  # (N, D)
    actions: np.ndarray,  # (N,) int in [0, action_size)
    action_size: int,
    episode_ids: np.ndarray,  # (N,) episode label of each row; splits are by episode
    seed: int = 0,
    kind: Literal["logistic", "hgb"] = "hgb",
    held_out_fraction: float = 0.2,
    calibrate: bool = True,
    min_prob: float = 1e-3,
) -> BehaviorModel:
    """Fit mu(a | s) with scikit-learn and measure its held-out log-loss.

    Episodes are split into held-out (``held_out_fraction``) and train. With ``calibrate``, a
    quarter of the train episodes is kept apart to fit a temperature-scaling calibration
    (Guo et al. 2017) of the classifier with scikit-learn's ``CalibratedClassifierCV``.
    ``kind="logistic"`` is a multinomial logistic regression on standardised features;
    ``kind="hgb"`` is a histogram gradient-boosting classifier (non-linear behaviour such as a
    trained agent's epsilon-greedy policy).
    """
    from sklearn.metrics import log_loss

    x = np.asarray(observations, dtype=np.float32)
    a = np.asarray(actions, dtype=np.int64).reshape(-1)
    ids = np.asarray(episode_ids).reshape(-1)
    if not (len(x) == len(a) == len(ids)):
        raise ValueError(f"observations, actions and episode_ids need the same number of rows; "
                         f"got {len(x)}, {len(a)} and {len(ids)}")
    labels = np.unique(ids)
    if len(labels) < (3 if calibrate else 2):
        raise ValueError(f"fitting a behaviour model needs at least {3 if calibrate else 2} "
                         f"episodes to split by episode; got {len(labels)}")
    rng = np.random.default_rng(seed)
    train_eps, held_eps = _split_episodes(labels, held_out_fraction, rng)
    fit_eps, cal_eps = _split_episodes(train_eps, 0.25, rng) if calibrate else (train_eps, None)

    clf = _fit_classifier(x, a, ids, fit_eps, cal_eps, kind, seed)

    model = BehaviorModel(clf, int(action_size), float(min_prob), float("nan"), train_eps, held_eps)
    held_rows = np.isin(ids, held_eps)
    loss = log_loss(a[held_rows], model.action_probs(x[held_rows]), labels=np.arange(action_size))
    return BehaviorModel(clf, int(action_size), float(min_prob), float(loss), train_eps, held_eps)


def _fit_classifier(x, a, ids, fit_eps, cal_eps, kind: str, seed: int):
    """The classifier fitted on the rows of ``fit_eps``, temperature-scaled on those of ``cal_eps`` (if any)."""
    fit_rows = np.isin(ids, fit_eps)
    clf = _classifier(kind, seed).fit(x[fit_rows], a[fit_rows])
    if cal_eps is not None:
        from sklearn.calibration import CalibratedClassifierCV
        from sklearn.frozen import FrozenEstimator

        cal_rows = np.isin(ids, cal_eps)
        clf = CalibratedClassifierCV(FrozenEstimator(clf), method="temperature").fit(x[cal_rows], a[cal_rows])
    return clf


def expected_calibration_error(probs: np.ndarray, actions: np.ndarray, n_bins: int = 10) -> float:
    """ECE of (N, A) action probabilities: |accuracy - confidence| of the top action, averaged over confidence bins."""
    conf = probs.max(axis=1)
    hit = probs.argmax(axis=1) == np.asarray(actions).reshape(-1)
    bins = np.minimum((conf * n_bins).astype(int), n_bins - 1)
    return float(sum(abs(hit[bins == b].mean() - conf[bins == b].mean()) * (bins == b).mean()
                     for b in range(n_bins) if (bins == b).any()))


@dataclass(frozen=True, eq=False)
class CrossFit:
    """Out-of-fold propensities: fold ``k``'s rows are scored by ``models[k]``, fitted without fold ``k``."""

    probs: np.ndarray  # (N,) mu(a_t | s_t) of the logged actions, out of fold
    fold_of_row: np.ndarray  # (N,) int, the fold whose model scored each row
    models: list  # (k,) BehaviorModel fitted on the other folds
    log_loss: float  # out-of-fold log-loss, nats per step, over every row
    calibration_ece: float  # expected calibration error of the out-of-fold action probabilities


def cross_fit_behavior(
    observations: np.ndarray,  # (N, D)
    actions: np.ndarray,  # (N,)
    action_size: int,
    episode_ids: np.ndarray,  # (N,) folds are made of whole episodes
    folds: int = 5,
    seed: int = 0,
    kind: Literal["logistic", "hgb"] = "hgb",
    calibrate: bool = True,
    min_prob: float = 1e-3,
) -> CrossFit:
    """mu(a | s) of every row from a model that never saw the row's episode (k folds by episode)."""
    from sklearn.metrics import log_loss
    from sklearn.model_selection import GroupKFold

    x = np.asarray(observations, dtype=np.float32)
    a = np.asarray(actions, dtype=np.int64).reshape(-1)
    ids = np.asarray(episode_ids).reshape(-1)
    labels = np.unique(ids)
    if len(labels) < max(2, folds):
        raise ValueError(f"cross-fitting a behaviour model with {folds} folds needs at least {folds} episodes; "
                         f"got {len(labels)}")
    rng = np.random.default_rng(seed)
    all_probs, fold_of_row, models = np.zeros((len(a), action_size)), np.full(len(a), -1), []
    splitter = GroupKFold(n_splits=folds, shuffle=True, random_state=seed)
    for k, (train_rows, score_rows) in enumerate(splitter.split(x, a, groups=ids)):
        train_eps = np.unique(ids[train_rows])
        fit_eps, cal_eps = _split_episodes(train_eps, 0.25, rng) if calibrate and len(train_eps) > 2 else (train_eps, None)
        clf = _fit_classifier(x, a, ids, fit_eps, cal_eps, kind, seed)
        model = BehaviorModel(clf, int(action_size), float(min_prob), float("nan"), train_eps, np.unique(ids[score_rows]))
        all_probs[score_rows] = model.action_probs(x[score_rows])
        fold_of_row[score_rows] = k
        models.append(model)
    loss = log_loss(a, all_probs, labels=np.arange(action_size))
    probs = all_probs[np.arange(len(a)), a]
    return CrossFit(probs, fold_of_row, models, float(loss), expected_calibration_error(all_probs, a))


@dataclass(frozen=True, eq=False)
class BehaviorProbs:
    probs: np.ndarray  # (N,) mu(a_t | s_t) of the logged actions
    source: Literal["logged", "model"]
    log_loss: float | None  # out-of-fold log-loss of the model; None for logged propensities
    cross_fit: CrossFit | None  # the folds and their models; None for logged propensities


def behavior_probs(
    observations: np.ndarray,  # (N, D)
    actions: np.ndarray,  # (N,)
    action_size: int,
    episode_ids: np.ndarray,  # (N,)
    propensity: np.ndarray | None = None,  # (N,) logged mu(a_t | s_t), if the source has one
    seed: int = 0,
    **fit_kwargs,
) -> BehaviorProbs:
    """The logged propensity when present, otherwise a cross-fitted model's (``cross_fit_behavior``)."""
    if propensity is not None:
        p = np.asarray(propensity, dtype=np.float64).reshape(-1)
        bad = np.flatnonzero(~((p > 0) & (p <= 1)))
        if bad.size:
            raise ValueError(f"propensity, row {bad[0]}: {p[bad[0]]} is not in (0, 1]")
        return BehaviorProbs(p, "logged", None, None)
    fit = cross_fit_behavior(observations, actions, action_size, episode_ids, seed=seed, **fit_kwargs)
    return BehaviorProbs(fit.probs, "model", fit.log_loss, fit)
