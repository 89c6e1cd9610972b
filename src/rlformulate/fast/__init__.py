"""A faster training path for d3rlpy's algorithms: tensor-backed batch sampling, d3rlpy's own updates."""

from rlformulate.fast.loop import fast_fitter
from rlformulate.fast.sampler import TransitionSampler, UnsupportedDataset

__all__ = ["TransitionSampler", "UnsupportedDataset", "fast_fitter"]
