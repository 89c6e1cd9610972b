"""Registered feature transforms for derived state features.

A transform is a class with a pydantic ``Params`` model and a ``__call__`` that maps the base
feature columns to one new column. Adding a transform is one class plus ``@register_transform``.
The same call serves the logged table (offline) and rollouts (online, with fresh noise).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

Inputs = dict[str, np.ndarray]  # feature name -> (n,) values

_TRANSFORMS: dict[str, type[Transform]] = {}


class Transform:
    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid")

    def __init__(self, params: BaseModel):
        self.params = params

    def inputs(self) -> list[str]:
        """Base features this transform reads."""
        return []

    def __call__(self, inputs: Inputs, n: int, rng: np.random.Generator) -> np.ndarray:  # (n,)
        raise NotImplementedError


def register_transform(name: str):
    def deco(cls: type[Transform]) -> type[Transform]:
        _TRANSFORMS[name] = cls
        return cls

    return deco


def transform_names() -> list[str]:
    return sorted(_TRANSFORMS)


def build_transform(name: str, params: dict) -> Transform:
    """Instantiate a registered transform; raises ValueError naming what is wrong."""
    if name not in _TRANSFORMS:
        raise ValueError(f"unknown transform {name!r}; known: {transform_names()}")
    cls = _TRANSFORMS[name]
    try:
        return cls(cls.Params.model_validate(params))
    except ValidationError as err:
        first = err.errors()[0]
        loc = ".".join(map(str, first["loc"]))
        raise ValueError(f"transform {name!r} params.{loc}: {first['msg']}") from None


@register_transform("gaussian_noise")
class GaussianNoise(Transform):
    """Independent N(mean, std^2) noise: a feature that carries no information (the paper's S_more)."""

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid")
        mean: float = Field(0.0, description="Mean of the noise.")
        std: float = Field(1.0, gt=0, description="Standard deviation of the noise.")

    def __call__(self, inputs: Inputs, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.normal(self.params.mean, self.params.std, size=n).astype(np.float32)


@register_transform("affine")
class Affine(Transform):
    """``scale * source + shift``: a rescaled copy of a base feature."""

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid")
        source: str = Field(description="Base feature to transform.")
        scale: float = Field(1.0, description="Multiplier.")
        shift: float = Field(0.0, description="Offset.")

    def inputs(self) -> list[str]:
        return [self.params.source]

    def __call__(self, inputs: Inputs, n: int, rng: np.random.Generator) -> np.ndarray:
        x = np.asarray(inputs[self.params.source], dtype=np.float32)
        return (self.params.scale * x + self.params.shift).astype(np.float32)
