"""Study configuration: pydantic models loaded from YAML, with ``--set a.b=c`` overrides.

The models are declarative (they build nothing) and are also the Prefect flow parameters.
Every field carries help text; ``rlformulate validate`` and the README's reference are built
from them.
"""

from rlformulate.config.load import ConfigError, apply_overrides, load_config
from rlformulate.config.study import (
    BootstrapConfig,
    CandidateConfig,
    CQLConfig,
    DatasetConfig,
    DerivedFeatureConfig,
    FQEConfig,
    GroundTruthConfig,
    OPEConfig,
    RewardConfig,
    RuntimeConfig,
    SelectionConfig,
    StudyConfig,
)

__all__ = [
    "BootstrapConfig",
    "CandidateConfig",
    "ConfigError",
    "CQLConfig",
    "DatasetConfig",
    "DerivedFeatureConfig",
    "FQEConfig",
    "GroundTruthConfig",
    "OPEConfig",
    "RewardConfig",
    "RuntimeConfig",
    "SelectionConfig",
    "StudyConfig",
    "apply_overrides",
    "load_config",
]
