"""The registry of study kinds: every shipped kind registered once, dispatch by ``kind``."""

import pytest

from rlformulate import ConfigError, load_config, parse_config
from rlformulate.studies import registry
from rlformulate.studies.online_eval import OnlineEvalConfig
from rlformulate.studies.ope_quality import OPEQualityStudyConfig
from rlformulate.studies.reward import RewardStudyConfig
from rlformulate.studies.state_space import StudyConfig
from tests.flows.tiny import QUICK


def test_shipped_kinds_are_registered_with_their_models_and_flows():
    assert registry.known_kinds() == ["online_eval", "ope_quality", "reward", "state_space"]
    models = {k.name: k.config for k in registry.kinds()}
    assert models == {"state_space": StudyConfig, "reward": RewardStudyConfig, "ope_quality": OPEQualityStudyConfig,
                      "online_eval": OnlineEvalConfig}
    assert registry.get("reward").flow == "rlformulate.flows.reward:run_reward_study"


def test_load_and_parse_dispatch_on_kind():
    cfg = load_config(QUICK)
    assert isinstance(cfg, StudyConfig)
    assert parse_config(cfg.model_dump(mode="json", by_alias=True)) == cfg
    with pytest.raises(ConfigError, match="kind: 'bandit' is not a study kind"):
        parse_config({"kind": "bandit"}, "stored")


def test_a_kind_registers_once():
    kind = registry.get("state_space")
    assert registry.register(kind) is kind  # the same record again is a no-op
    with pytest.raises(ValueError, match="already registered"):
        registry.register(registry.StudyKind("state_space", RewardStudyConfig, kind.validate, kind.flow, kind.render))
    with pytest.raises(KeyError, match="unknown study kind 'bandit'"):
        registry.get("bandit")
