"""Whether FQE has converged: does the mean value of the initial states still move over the last epochs?"""

from __future__ import annotations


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
