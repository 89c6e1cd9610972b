"""Whether FQE has converged: does the mean value of the initial states still move over the last epochs?"""

from __future__ import annotations

import logging

from rlformulate.config.sections import FQEConfig

LOG = logging.getLogger("rlformulate")


def fqe_convergence(curve: list[float], window: int, tolerance: float, floor: float = 1.0) -> dict:
    """Convergence of a per-epoch curve of mean V(s0).

    ``drift`` = (max - min of the last ``window`` epochs) / max(|last value|, ``floor``): the relative
    movement at the end of training (``floor`` keeps values near 0 from inflating it). ``converged``
    is ``drift <= tolerance``; None when the curve has fewer than ``window`` epochs (it cannot be told).
    """
    tail = [float(v) for v in curve[-window:]]
    if len(tail) < max(2, window):
        return {"converged": None, "drift": None, "window": window, "tolerance": tolerance, "epochs": len(curve)}
    drift = (max(tail) - min(tail)) / max(abs(tail[-1]), floor)
    return {"converged": bool(drift <= tolerance), "drift": drift, "window": window, "tolerance": tolerance,
            "epochs": len(curve)}


def check_convergence(curve: list[float], cfg: FQEConfig, label: str) -> dict:
    """FQE's convergence (``rlformulate.ope.fqe.convergence``) under ``cfg``'s window and tolerance; warns when not."""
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
