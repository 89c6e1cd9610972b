"""Buffered random draws for the per-update loops of the simulator.

The tasks and the operator draw a few random numbers per 200 ms update; a numpy ``Generator``
call per scalar would cost more than the update itself. ``RandomStream`` draws blocks of uniforms
and normals from one ``Generator`` and hands them out one at a time, so a seeded episode is
reproducible and fast.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["RandomStream"]


class RandomStream:
    """Scalar uniforms / normals served from blocks drawn from ``rng``.

    Args:
        rng: The generator every draw comes from (e.g. the env's ``np_random``).
        block: Numbers drawn per refill.
    """

    def __init__(self, rng: np.random.Generator, block: int = 4096):
        self.rng = rng
        self._block = block
        self._u = rng.random(block).tolist()
        self._n = rng.standard_normal(block).tolist()
        self._iu = 0
        self._in = 0

    def uniform(self) -> float:
        """One draw from U[0, 1)."""
        if self._iu >= self._block:
            self._u = self.rng.random(self._block).tolist()
            self._iu = 0
        v = self._u[self._iu]
        self._iu += 1
        return v

    def normal(self, mean: float = 0.0, sd: float = 1.0) -> float:
        """One draw from N(mean, sd^2)."""
        if self._in >= self._block:
            self._n = self.rng.standard_normal(self._block).tolist()
            self._in = 0
        v = self._n[self._in]
        self._in += 1
        return mean + sd * v

    def lognormal(self, median: float, sigma: float) -> float:
        """One draw with log-normal distribution of the given median."""
        return median * math.exp(sigma * self.normal())

    def integer(self, n: int) -> int:
        """One draw from {0, ..., n-1}."""
        return min(int(self.uniform() * n), n - 1)

    def bernoulli(self, p: float) -> bool:
        return self.uniform() < p
