"""Study configuration: the shared pydantic sections, YAML loading and ``--set a.b=c`` overrides.

The models are declarative (they build nothing) and are also the Prefect flow parameters.
Every field carries help text; ``rlformulate validate`` and the config reference (docs/reference/config.md) are built
from them. Each study kind's own model lives in its package (``rlformulate.studies.<kind>``);
``rlformulate.studies.load_config`` reads a config of any kind.
"""

from rlformulate.config.load import (
    ConfigError,
    apply_overrides,
    read_config,
    validate_model,
)
from rlformulate.config.sections import (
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
    StrictModel,
    StudyBase,
    TableSchemaConfig,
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
    "StrictModel",
    "StudyBase",
    "TableSchemaConfig",
    "apply_overrides",
    "read_config",
    "validate_model",
]
