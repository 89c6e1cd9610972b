"""State utilization (Singh et al. 2024): how much an agent's Q-values depend on each feature.

For feature i: shuffle column i across a batch (other columns fixed); D_i is the mean Euclidean
distance between the Q-value vectors before and after; SU_i = D_i / sum_j D_j. A modality's
share is the sum of SU_i over its features.

An agent whose Q-values move for no feature (every D_i = 0, e.g. a constant Q-function) uses
none of them: its SU is undefined, NaN for every feature and group (``null`` in ``result.json``),
not a uniform share that would look like an agent using all features equally.
"""

from __future__ import annotations

import numpy as np


def q_values(algo, observations: np.ndarray) -> np.ndarray:
    """Q(s, a) for every action, shape (N, A)."""
    obs = np.asarray(observations, dtype=np.float32)
    n_actions = algo.action_size
    return np.stack([algo.predict_value(obs, np.full(len(obs), a)) for a in range(n_actions)], axis=1)


def state_utilization(
    algo,
    observations: np.ndarray,  # (N, D) in the agent's own feature order
    features: list[str],
    groups: dict[str, list[str]],
    seed: int = 0,
    repeats: int = 3,
) -> dict:
    """Per-feature SU (sums to 1) and per-group shares over ``groups`` (features not listed: 'other').

    All NaN when the agent uses no feature (sum_j D_j = 0).
    """
    rng = np.random.default_rng(seed)
    obs = np.asarray(observations, dtype=np.float32)
    base = q_values(algo, obs)
    dist = np.zeros(len(features))
    for i in range(len(features)):
        for _ in range(repeats):
            shuffled = obs.copy()
            shuffled[:, i] = rng.permutation(shuffled[:, i])
            dist[i] += np.linalg.norm(q_values(algo, shuffled) - base, axis=1).mean() / repeats
    su = dist / dist.sum() if dist.sum() > 0 else np.full(len(features), np.nan)
    by_feature = {f: float(v) for f, v in zip(features, su)}
    owner = {f: g for g, cols in groups.items() for f in cols}
    by_group: dict[str, float] = {}
    for f, v in by_feature.items():
        by_group[owner.get(f, "other")] = by_group.get(owner.get(f, "other"), 0.0) + v
    return {"features": by_feature, "groups": by_group}
