"""Off-policy evaluation: estimates with confidence intervals."""

from rlformulate.ope.bootstrap import Estimate, bootstrap_ensemble_mean, bootstrap_mean

__all__ = ["Estimate", "bootstrap_ensemble_mean", "bootstrap_mean"]
