"""Candidate state spaces, their projections, and the union of the candidates.

A state space is an ordered list of columns: base features of the logged table, then derived
features computed by registered transforms. FQE sees the union of all candidates; a
candidate's policy sees its projection of the union (``projection_indices``).
"""

from __future__ import annotations

import itertools
import zlib
from dataclasses import dataclass, field

import numpy as np

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import (
    CandidateConfig,
    DerivedFeatureConfig,
    GroupCandidatesConfig,
)
from rlformulate.formulation.transforms import Transform, build_transform


@dataclass(frozen=True)
class DerivedFeature:
    name: str
    transform: Transform
    spec: DerivedFeatureConfig

    def seed_key(self) -> int:
        return zlib.crc32(self.name.encode())


@dataclass(frozen=True)
class StateSpace:
    name: str
    base: tuple[str, ...]
    derived: tuple[DerivedFeature, ...] = field(default=())

    @property
    def columns(self) -> list[str]:
        return list(self.base) + [d.name for d in self.derived]

    @property
    def dim(self) -> int:
        return len(self.base) + len(self.derived)


def build_space(cand: CandidateConfig, groups: dict[str, list[str]], index: int) -> StateSpace:
    """Resolve a candidate config against the table's feature groups. Raises ConfigError."""
    known = [c for cols in groups.values() for c in cols]
    base: list[str] = []
    for j, g in enumerate(cand.groups):
        if g not in groups:
            raise ConfigError(
                f"candidates[{index}].groups[{j}]: candidate {cand.name!r} names unknown feature group "
                f"{g!r}; the dataset has groups {sorted(groups)}"
            )
        base += [c for c in groups[g] if c not in base]
    for j, f in enumerate(cand.features):
        if f not in known:
            raise ConfigError(
                f"candidates[{index}].features[{j}]: candidate {cand.name!r} names unknown feature "
                f"{f!r}; the dataset has features {known}"
            )
        if f in base:
            raise ConfigError(f"candidates[{index}].features[{j}]: feature {f!r} is listed twice")
        base.append(f)
    derived = []
    for j, d in enumerate(cand.derived):
        where = f"candidates[{index}].derived[{j}]"
        if d.name in known:
            raise ConfigError(f"{where}.name: {d.name!r} is already a base feature of the dataset")
        try:
            tf = build_transform(d.transform, d.params)
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        for src in tf.inputs():
            if src not in known:
                raise ConfigError(f"{where}: transform input {src!r} is not a feature of the dataset")
        derived.append(DerivedFeature(d.name, tf, d))
    if not base and not derived and cand.policy != "random":
        raise ConfigError(f"candidates[{index}]: candidate {cand.name!r} has no features")
    return StateSpace(cand.name, tuple(base), tuple(derived))


def study_space(state: CandidateConfig, groups: dict[str, list[str]]) -> StateSpace:
    """The one state space of a reward or OPE-quality study (its ``state``). Raises ConfigError.

    A ``state`` that names nothing means every base feature (S_orig); errors name ``state``.
    """
    if not (state.features or state.groups or state.derived):
        state = CandidateConfig(name=state.name, groups=list(groups))
    try:
        return build_space(state, groups, 0)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("candidates[0]", "state", 1).replace("candidate ", "state ", 1)) from None


def union_space(spaces: list[StateSpace], feature_order: list[str]) -> StateSpace:
    """Union of the candidates: base features in table order, then derived in first-seen order.

    Two candidates may share a derived feature only if they declare it identically.
    """
    base = {f for s in spaces for f in s.base}
    derived: dict[str, DerivedFeature] = {}
    for s in spaces:
        for d in s.derived:
            if d.name in derived and derived[d.name].spec != d.spec:
                raise ConfigError(
                    f"derived feature {d.name!r} is declared differently by two candidates "
                    f"(one is {s.name!r}); give them different names"
                )
            derived.setdefault(d.name, d)
    return StateSpace("union", tuple(f for f in feature_order if f in base), tuple(derived.values()))


def projection_indices(space: StateSpace, union: StateSpace) -> np.ndarray:
    """Column indices of ``space`` inside ``union``, shape (space.dim,)."""
    pos = {c: i for i, c in enumerate(union.columns)}
    return np.array([pos[c] for c in space.columns], dtype=np.int64)


def observe(
    space: StateSpace,
    inputs: dict[str, np.ndarray],  # base feature -> (n,)
    rng_for: "callable",
) -> np.ndarray:
    """Stack a space's columns into an (n, dim) float32 matrix; derived features draw from rng_for(feature)."""
    n = len(next(iter(inputs.values())))
    cols = [np.asarray(inputs[f], dtype=np.float32) for f in space.base]
    for d in space.derived:
        cols.append(d.transform(inputs, n, rng_for(d)))
    return np.stack(cols, axis=1).astype(np.float32) if cols else np.zeros((n, 0), np.float32)


def offline_observations(space: StateSpace, frame, seed: int) -> np.ndarray:
    """The space's (N, dim) observations over the logged table.

    Derived noise is a fixed function of (seed, feature name), so every candidate and FQE see
    the same values for the same derived column.
    """
    needed = set(space.base) | {c for d in space.derived for c in d.transform.inputs()}
    inputs = {c: frame[c].to_numpy() for c in needed} or {"_n": np.zeros(len(frame))}
    return observe(space, inputs, lambda d: np.random.default_rng([seed, d.seed_key()]))


def group_candidates(spec: GroupCandidatesConfig, groups: list[str]) -> list[dict]:
    """The candidate configs of ``candidates: {from_groups: ...}``, named after their groups (``task+physio``).

    ``all_combinations``: every non-empty combination, smaller ones first, groups in the dataset's order.
    Raises ConfigError naming an unknown or repeated group.
    """
    if spec.groups is not None:
        groups = list(spec.groups)
    if spec.from_groups == "all_combinations":
        combos = [list(c) for k in range(1, len(groups) + 1) for c in itertools.combinations(groups, k)]
    else:
        combos = spec.from_groups
        for i, combo in enumerate(combos):
            if not combo:
                raise ConfigError(f"candidates.from_groups[{i}]: an empty list of groups")
            for j, g in enumerate(combo):
                if g not in groups:
                    raise ConfigError(f"candidates.from_groups[{i}][{j}]: unknown feature group {g!r}; the dataset "
                                      f"has groups {groups}")
                if g in combo[:j]:
                    raise ConfigError(f"candidates.from_groups[{i}][{j}]: group {g!r} is listed twice")
    if spec.groups is None:
        out = [{"name": "+".join(c), "groups": list(c)} for c in combos]
    else:  # the study's own groups: their columns and derived features, in the groups' order
        out = [{"name": "+".join(c), "features": [f for g in c for f in spec.groups[g].features],
                "derived": [d.model_dump() for g in c for d in spec.groups[g].derived]} for c in combos]
    if spec.include_random:
        out.append({"name": "random", "policy": "random"})
    return out
