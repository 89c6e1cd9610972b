"""A fitted FQE as the Q-model the DM and DR estimators read (``rlformulate.ope.estimators.QModel``)."""

from __future__ import annotations

import numpy as np


class FQEQModel:
    """A fitted d3rlpy ``DiscreteFQE`` as a :class:`QModel`: Q(s, a) for every action.

    ``observations`` must be in the space the FQE was fitted on (the union space).
    """

    def __init__(self, fqe, action_size: int | None = None):
        if fqe.impl is None:
            raise ValueError("FQEQModel needs a fitted (or built) DiscreteFQE")
        self.fqe = fqe
        self.action_size = int(action_size if action_size is not None else fqe.action_size)

    def q_values(self, observations: np.ndarray) -> np.ndarray:  # (N, D) -> (N, A)
        obs = np.asarray(observations, dtype=np.float32)
        n = len(obs)
        return np.stack(
            [np.asarray(self.fqe.predict_value(obs, np.full(n, a, dtype=np.int64))).reshape(n)
             for a in range(self.action_size)],
            axis=1,
        ).astype(np.float64)
