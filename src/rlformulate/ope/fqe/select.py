"""FQE's own settings chosen from the data, per policy: each setting of a grid scored on held-out episodes.

No ground truth is used. The episodes are split once (seeded) into a training part and a held-out
part (``holdout`` of the episodes, at least one). Each setting of ``ope.fqe.select.grid`` (overrides
of ``ope.fqe``: learning rate, target update period, steps, network, batch) fits one FQE on the
training episodes and is scored on the held-out transitions (d3rlpy's: a timeout-ended episode has
no last transition, a terminal one's next state counts 0), from Q(s, a) and the one-sample backup
y = r + gamma (1 - terminal) V(s'), V(s') = Q(s', pi(s')) (sum_a pi(a | s') Q(s', a) if stochastic):

- ``score: bvft`` (the default): BVFT, Zhang & Jiang 2021, implemented from the paper (``bvft_scores``);
- ``score: td``: the mean squared TD error, mean (Q - y)^2. Its expectation is the squared Bellman
  error plus E[Var(y | s, a)], and that second term depends on Q: a Q-function whose backups vary
  little scores well for it. On the tabular MDP of tests/ope/fqe/test_select.py the TD error picks a
  setting that never refreshed its target network (RMSE to Q^pi 0.64) over the best one (0.40);
  BVFT picks the best.

The chosen setting (smallest score) is then fitted on all the data, as ``ope.fqe`` would be, ensemble
included (``rlformulate.ope.fqe.fit.fit_fqe_ensemble``).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import asdict, dataclass

import numpy as np
import torch

from rlformulate.config.sections import FQEConfig, FQESetting

LOG = logging.getLogger("rlformulate")

_SHORT = {"learning_rate": "lr", "target_update_interval": "tui", "n_steps": "steps", "hidden_units": "h",
          "batch_size": "bs"}


def setting_name(setting: FQESetting) -> str:
    """A setting's name for MLflow keys: its ``name``, else its overrides, e.g. ``lr0.0003_tui200``."""
    if setting.name:
        return setting.name
    parts = []
    for field, value in setting.overrides().items():
        text = "x".join(str(v) for v in value) if isinstance(value, list) else f"{value:g}" if isinstance(value, float) \
            else str(value)
        parts.append(f"{_SHORT[field]}{text}")
    return "_".join(parts) or "base"


def apply_setting(cfg: FQEConfig, setting: FQESetting) -> FQEConfig:
    """``cfg`` with the setting's overrides, validated as an FQEConfig (and no selection of its own)."""
    return FQEConfig.model_validate({**cfg.model_dump(), **setting.overrides(), "select": None})


def split_episodes(episodes: np.ndarray, holdout: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the training and the held-out episodes: ``holdout`` of the episodes (at least 1) held out, seeded."""
    ids = np.unique(episodes)
    if len(ids) < 2:
        raise ValueError("choosing FQE's settings (ope.fqe.select) needs at least 2 episodes: one is held out")
    n_out = min(len(ids) - 1, max(1, round(holdout * len(ids))))
    held = np.random.default_rng([seed, 7919]).choice(ids, size=n_out, replace=False)
    out = np.isin(episodes, held)
    return np.flatnonzero(~out), np.flatnonzero(out)


def held_out_td_error(fqe, policy, dataset, gamma: float) -> float:
    """Mean squared TD error of a fitted DiscreteFQE on the transitions of ``dataset`` (a d3rlpy MDPDataset)."""
    q_sa, y = _backup_terms(fqe, policy, dataset, gamma)
    return float(np.mean((q_sa - y) ** 2))


def _backup_terms(fqe, policy, dataset, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Q(s, a) and the one-sample backup y = r + gamma (1 - terminal) V(s') on every transition of ``dataset``, (N,) each."""
    from rlformulate.ope.fqe.expected import is_stochastic
    from rlformulate.ope.fqe.qmodel import FQEQModel
    from rlformulate.training.fast.sampler import TransitionSampler

    t = TransitionSampler(dataset)
    if t.n_transitions == 0:
        raise ValueError("the held-out episodes have no transitions")
    obs, nxt = t.observations.numpy(), t.next_observations.numpy()
    q = FQEQModel(fqe)
    q_sa = np.take_along_axis(q.q_values(obs), t.actions.numpy().astype(np.int64).reshape(-1, 1), axis=1)[:, 0]
    q_next = q.q_values(nxt)  # (N, A)
    if is_stochastic(policy):
        with torch.no_grad():
            probs = policy.target_action_probs(torch.as_tensor(nxt)).numpy().astype(np.float64)
        v_next = (probs * q_next).sum(axis=1)
    else:
        v_next = np.take_along_axis(q_next, np.asarray(policy.predict(nxt), dtype=np.int64).reshape(-1, 1), axis=1)[:, 0]
    return q_sa, t.rewards.numpy()[:, 0] + gamma * (1.0 - t.terminals.numpy()[:, 0]) * v_next


def bvft_loss(q: np.ndarray, y: np.ndarray, bins: int) -> np.ndarray:
    """BVFT's pairwise losses at one resolution: (k, k), L[i, j] = Q_i's Bellman error on the (Q_i, Q_j) grid.

    ``q`` (k, N): Q_i(s_n, a_n); ``y`` (k, N): Q_i's one-sample backup. The transitions are partitioned
    into the cells of a ``bins`` x ``bins`` grid over (Q_i, Q_j) (each axis over that function's range),
    and the backup of Q_i is projected onto the functions constant on those cells (its mean in each
    cell): L[i, j] = sqrt( mean_n (Q_i(s_n, a_n) - mean of y_i over n's cell)^2 ).
    """
    k, _ = q.shape
    lo, hi = q.min(axis=1, keepdims=True), q.max(axis=1, keepdims=True)
    cell = np.minimum(((q - lo) / np.maximum(hi - lo, 1e-12) * bins).astype(np.int64), bins - 1)  # (k, N)
    loss = np.zeros((k, k))
    for i in range(k):
        for j in range(k):
            ids = np.unique(cell[i] * bins + cell[j], return_inverse=True)[1]
            means = np.bincount(ids, weights=y[i]) / np.bincount(ids)
            loss[i, j] = np.sqrt(np.mean((q[i] - means[ids]) ** 2))
    return loss


def bvft_scores(q: np.ndarray, y: np.ndarray, resolutions: list[int] | None = None) -> tuple[np.ndarray, int]:
    """BVFT (Zhang & Jiang 2021) scores of k Q-functions from their values on N logged transitions; (scores (k,), bins).

    Q_i's score is max_j L[i, j] (``bvft_loss``): its Bellman error measured in a space just rich
    enough to tell Q_i from every other candidate. The cell means average the backups' noise away,
    which the plain TD error cannot, and the projection keeps a Q-function from scoring well only
    because its backups vary little. The smallest score wins.

    The grid's resolution trades the projection's bias (coarse cells mix unlike states) against the
    noise of cell means (fine cells hold few transitions). Our rule, not the paper's: ``bins`` per
    axis from 2, 4, 8, ... up to N / 4 (or ``resolutions``), and the resolution is the one whose best
    candidate's score is smallest; all candidates are compared at that one resolution.
    """
    q, y = np.asarray(q, dtype=np.float64), np.asarray(y, dtype=np.float64)
    n = q.shape[1]
    resolutions = resolutions or [2**p for p in range(1, 20) if 2**p <= max(2, n // 4)]
    best = None
    for bins in resolutions:
        scores = bvft_loss(q, y, bins).max(axis=1)
        if best is None or scores.min() < best[0].min():
            best = (scores, bins)
    return best


@dataclass(frozen=True)
class Selection:
    """What the grid gave: every setting's held-out score and the chosen one."""

    chosen: str
    scores: dict[str, float]  # setting name -> held-out TD error
    settings: dict[str, dict]  # setting name -> its overrides
    n_train_episodes: int
    n_held_out_episodes: int

    def to_dict(self) -> dict:
        return asdict(self)

    def metrics(self) -> dict[str, float]:
        return {f"fqe.select.{name}.score": s for name, s in self.scores.items()}

    def params(self) -> dict[str, str]:
        return {"fqe.select.chosen": self.chosen}


def select_fqe_setting(policy, observations: np.ndarray, dataset, rewards: np.ndarray, cfg: FQEConfig, gamma: float,
                       seed: int, label: str = "fqe") -> tuple[FQEConfig, Selection]:
    """Score every setting of ``cfg.select.grid`` by held-out TD error; returns (the chosen FQEConfig, the Selection)."""
    from rlformulate.data.table import to_mdp_dataset
    from rlformulate.ope.fqe.fit import fit_fqe

    if cfg.select is None:
        raise ValueError("select_fqe_setting needs ope.fqe.select")
    episodes = dataset.frame[dataset.schema.episode].to_numpy()
    train, held = split_episodes(episodes, cfg.select.holdout, seed)

    def part(rows):
        sub = dataclasses.replace(dataset, frame=dataset.frame.iloc[rows].reset_index(drop=True))
        return sub, to_mdp_dataset(observations[rows], sub, rewards[rows])

    train_ds, held_ds = part(train)[1], part(held)[1]
    train_init = observations[train][np.flatnonzero(dataset.frame[dataset.schema.step].to_numpy()[train] == 0)]
    settings, configs, terms = {}, {}, {}
    for setting in cfg.select.grid:
        name = setting_name(setting)
        if name in terms:
            raise ValueError(f"ope.fqe.select.grid: two settings are both named {name!r}; give them a name")
        c = apply_setting(cfg, setting).model_copy(update={"ensemble": 1})
        fqe, _ = fit_fqe(policy, train_ds, c, gamma, seed, train_init, label=f"{label} select {name}")
        terms[name] = _backup_terms(fqe, policy, held_ds, gamma)
        settings[name], configs[name] = setting.overrides(), apply_setting(cfg, setting)
    names = list(terms)
    q, y = np.stack([terms[n][0] for n in names]), np.stack([terms[n][1] for n in names])
    if cfg.select.score == "bvft":
        values, bins = bvft_scores(q, y)
        scores = dict(zip(names, values.tolist()))
        LOG.info("%s: BVFT on %d held-out transitions, %d x %d value grid", label, q.shape[1], bins, bins)
    else:
        scores = dict(zip(names, np.mean((q - y) ** 2, axis=1).tolist()))
    for name in names:
        LOG.info("%s: FQE setting %s: held-out %s score %.4g", label, name, cfg.select.score, scores[name])
    chosen = min(scores, key=scores.get)
    LOG.info("%s: FQE setting chosen from the data: %s", label, chosen)
    n_held = len(np.unique(episodes[held]))
    return configs[chosen], Selection(chosen, scores, settings, len(np.unique(episodes)) - n_held, n_held)
