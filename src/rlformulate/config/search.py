"""The ``search:`` section of a state-space study: every candidate at full budget, or successive halving over them.

With ``successive_halving`` or ``hyperband`` the candidates train in rungs of ``min_steps``,
``min_steps * reduction_factor``, ... up to ``max_steps`` CQL steps (each rung continues from the
candidate's last checkpoint), are scored with the study's FQE after each rung, and Optuna's pruner
keeps the top share (``rlformulate.studies.state_space.search``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from rlformulate.config.sections import StrictModel

STORAGE_ENV = "RLFORMULATE_OPTUNA_STORAGE"
"""Environment variable with the Optuna storage URL of a team stack (e.g. its PostgreSQL), when ``search.storage`` is unset."""


class SearchConfig(StrictModel):
    """How a state-space study spends its training budget over the candidates."""

    strategy: Literal["exhaustive", "successive_halving", "hyperband"] = Field(
        "exhaustive", description="'exhaustive': every candidate trains train.n_steps and is scored once (no rungs); "
        "'successive_halving': Optuna's SuccessiveHalvingPruner keeps the top 1/reduction_factor at each rung; "
        "'hyperband': Optuna's HyperbandPruner (several halving brackets with different first rungs)."
    )
    min_steps: int | None = Field(
        None, ge=1, description="CQL steps of the first rung (a multiple of train.n_steps_per_epoch). Default: "
        "max_steps / reduction_factor^2, rounded down to whole epochs."
    )
    max_steps: int | None = Field(
        None, ge=1, description="CQL steps of a candidate that survives every rung (a multiple of "
        "train.n_steps_per_epoch). Default: train.n_steps."
    )
    reduction_factor: int = Field(3, ge=2, description="Rung growth and the share kept: 1/reduction_factor survive a rung.")
    fqe_steps: Literal["scaled", "full"] = Field(
        "scaled", description="FQE steps at a rung below the last: 'scaled' = ope.fqe.n_steps * rung steps / "
        "max_steps (whole epochs, at least one); 'full' = ope.fqe.n_steps at every rung. The last rung's score is "
        "always the full assessment."
    )
    storage: str | None = Field(
        None, description="Optuna RDB storage URL (e.g. postgresql+psycopg://user:pass@host/optuna on the team stack). "
        f"Default: ${STORAGE_ENV}, else sqlite:///<output_dir>/<study>/optuna.db beside the MLflow store."
    )

    @property
    def adaptive(self) -> bool:
        return self.strategy != "exhaustive"

    def steps(self, n_steps: int, steps_per_epoch: int) -> tuple[int, int]:
        """(min_steps, max_steps) resolved against the study's ``train`` settings."""
        top = self.max_steps or n_steps
        low = self.min_steps or max(steps_per_epoch, top // self.reduction_factor ** 2 // steps_per_epoch * steps_per_epoch)
        return low, top

    def rungs(self, n_steps: int, steps_per_epoch: int) -> list[int]:
        """Cumulative CQL steps at the end of each rung: min_steps * reduction_factor^k, the last one max_steps."""
        low, top = self.steps(n_steps, steps_per_epoch)
        out = [low]
        while out[-1] < top:
            out.append(min(out[-1] * self.reduction_factor, top))
        return out


def check_search(search: SearchConfig, n_steps: int, steps_per_epoch: int) -> None:
    """Raise ValueError naming the ``search`` field whose steps do not fit the study's ``train`` settings."""
    if not search.adaptive:
        return
    low, top = search.steps(n_steps, steps_per_epoch)
    for field, value in (("min_steps", low), ("max_steps", top)):
        if value % steps_per_epoch:
            raise ValueError(f"search.{field}: {value} is not a multiple of train.n_steps_per_epoch "
                             f"({steps_per_epoch}); a rung trains whole epochs")
    if low > top:
        raise ValueError(f"search.min_steps: {low} is more than search.max_steps ({top}; default train.n_steps)")
