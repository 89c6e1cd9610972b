"""A faster training path for d3rlpy's algorithms: tensor-backed batch sampling, d3rlpy's own updates.

``fast_fitter`` is the offline loop (CQL, FQE); ``fit_online_fast`` the online one (Double DQN
collection: envs in lockstep, a tensor replay).
"""

from rlformulate.training.fast.loop import fast_fitter
from rlformulate.training.fast.online import ReplayTable, fit_online_fast
from rlformulate.training.fast.sampler import TransitionSampler, UnsupportedDataset

__all__ = ["ReplayTable", "TransitionSampler", "UnsupportedDataset", "fast_fitter", "fit_online_fast"]
