"""Pydantic model of a state-space selection study (``kind: state_space``)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, ValidationError, model_validator

from rlformulate.config.sections import (
    CandidateConfig,
    CQLConfig,
    DatasetConfig,
    GroupCandidatesConfig,
    RewardConfig,
    SelectionConfig,
    StudyBase,
)
from rlformulate.config.search import SearchConfig, check_search
from rlformulate.data.schemas import dataset_groups
from rlformulate.formulation.spaces import group_candidates


class StudyConfig(StudyBase):
    """A state-space selection study (``kind: state_space``)."""

    kind: Literal["state_space"] = Field(description="Study kind: one page per kind in the docs (docs/studies/).")
    candidates: list[CandidateConfig] = Field(
        min_length=1, description="Candidate state spaces: a list, or {from_groups: all_combinations / [[task], "
        "[task, physio]], include_random: false, groups: {position: {features: [x, y]}, ...}}, one candidate per "
        "combination of feature groups (the dataset's, or `groups` of the study's own), named after its groups "
        "(task+physio)."
    )
    reward: RewardConfig = Field(default_factory=RewardConfig, description="Reward used for training and OPE.")
    train: CQLConfig = Field(default_factory=CQLConfig, description="Offline RL agent per candidate.")
    selection: SelectionConfig = Field(default_factory=SelectionConfig, description="Selection rule.")
    search: SearchConfig = Field(
        default_factory=SearchConfig, description="Every candidate at full budget (exhaustive), or successive halving "
        "over them with Optuna's pruners (docs/studies/state-space.md)."
    )

    @model_validator(mode="before")
    @classmethod
    def _candidates_from_groups(cls, data):
        """``candidates: {from_groups: ...}`` becomes the list of candidates it stands for."""
        if not isinstance(data, dict) or not isinstance(data.get("candidates"), dict):
            return data
        try:
            spec = GroupCandidatesConfig.model_validate(data["candidates"])
        except ValidationError as err:
            first = err.errors()[0]
            if first["loc"][0] == "from_groups":
                raise ValueError("candidates.from_groups: expected 'all_combinations' or a list of group lists, "
                                 "e.g. [[task], [task, physio]]") from None
            raise ValueError(f"candidates.{'.'.join(map(str, first['loc']))}: {first['msg']}") from None
        try:
            dataset = DatasetConfig.model_validate(data.get("dataset"))
        except ValidationError:
            return data  # the dataset's own errors are reported; candidates cannot be resolved without it
        return {**data, "candidates": group_candidates(spec, dataset_groups(dataset))}

    @model_validator(mode="after")
    def _unique_names(self) -> StudyConfig:
        seen: set[str] = set()
        for i, cand in enumerate(self.candidates):
            if cand.name in seen:
                raise ValueError(f"candidates[{i}].name: duplicate candidate name {cand.name!r}")
            seen.add(cand.name)
            try:
                CQLConfig.model_validate({**self.train.model_dump(), **cand.train})
            except ValidationError as err:
                first = err.errors()[0]
                loc = ".".join(map(str, first["loc"]))
                raise ValueError(f"candidates[{i}].train.{loc}: {first['msg']}") from None
        check_search(self.search, self.train.n_steps, self.train.n_steps_per_epoch)
        return self

    def train_for(self, name: str) -> CQLConfig:
        """The study's CQL settings with the candidate's overrides applied."""
        cand = next(c for c in self.candidates if c.name == name)
        return CQLConfig.model_validate({**self.train.model_dump(), **cand.train})
