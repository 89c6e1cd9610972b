"""Reward candidates as weighted sums of logged reward components."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import RewardConfig
from rlformulate.data.table import LoggedDataset


@dataclass(frozen=True)
class RewardFunction:
    name: str
    weights: dict[str, float]  # component -> weight

    def relabel(self, dataset: LoggedDataset) -> np.ndarray:
        """Rewards of every logged row, shape (N,), float64. A pure function of the rows."""
        total = np.zeros(dataset.n_transitions, dtype=np.float64)
        for comp, w in self.weights.items():
            total += w * dataset.frame[dataset.component_column(comp)].to_numpy(dtype=np.float64)
        return total

    def of_components(self, components: dict[str, float]) -> float:
        """The reward of one online step, from the env's ``info['reward_components']``."""
        return float(sum(w * components[c] for c, w in self.weights.items()))


def build_reward(cfg: RewardConfig, components: list[str], where: str = "reward") -> RewardFunction:
    weights = cfg.weights if cfg.weights is not None else {c: 1.0 for c in components}
    for comp in weights:
        if comp not in components:
            raise ConfigError(
                f"{where}.weights.{comp}: unknown reward component; the dataset logs {components}"
            )
    return RewardFunction(cfg.name, dict(weights))
