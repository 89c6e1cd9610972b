"""Study kinds: ``kind`` in a config names its model (and, in ``flows``, its flow).

Adding a kind is a config model plus one line here and one in ``flows/__init__.py``.
"""

from __future__ import annotations

import importlib

# kind -> (config model, validator "module:function")
STUDY_KINDS: dict[str, tuple[str, str]] = {
    "state_space": ("rlformulate.config.study:StudyConfig", "rlformulate.validate:validate_study"),
    "reward": ("rlformulate.config.reward:RewardStudyConfig", "rlformulate.reward_study:validate_reward_study"),
    "ope_quality": ("rlformulate.config.ope_quality:OPEQualityStudyConfig", "rlformulate.quality_study:validate_ope_quality"),
}


def _load(path: str):
    module, _, attr = path.partition(":")
    return getattr(importlib.import_module(module), attr)


def known_kinds() -> list[str]:
    return sorted(STUDY_KINDS)


def config_model(kind: str):
    return _load(STUDY_KINDS[kind][0])


def validator(kind: str):
    return _load(STUDY_KINDS[kind][1])
