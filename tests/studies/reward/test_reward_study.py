"""The reward study's library pieces that need no training: config checks, data subsets, policy values."""

from pathlib import Path

import numpy as np
import pytest

from rlformulate import ConfigError, load_config
from rlformulate.policies.trained import episode_subset
from rlformulate.policies.wrappers import ProjectedPolicy, RandomPolicy
from rlformulate.studies.reward import (
    plan_reward_study,
    policy_values,
    validate_reward_study,
)

QUICK = Path(__file__).resolve().parents[3] / "configs/lunarlander/reward.quick.yaml"


def test_quick_config_plan():
    cfg = load_config(QUICK)
    assert [r.name for r in cfg.candidates] == ["f", "f_r1", "f_r2", "f_r3"]
    assert cfg.trained_policy("worst").data_fraction == 0.1 and cfg.trained_policy("best").data_fraction == 1.0
    assert cfg.train_for(cfg.trained_policy("worst").train).n_steps == 200
    assert "4 reward candidates" in validate_reward_study(cfg)


@pytest.mark.parametrize("override, message", [
    ("good=checkpoint:ddqn_final", "good: policy reference 'checkpoint:ddqn_final': the collector saves checkpoints "
                                   "['ddqn_avg', 'ddqn_best']"),
    ("rewards.2.weights={fuel: 1.0, terminall: 1.0}", "rewards[2].weights.terminall: unknown reward component"),
    ("state.features=[x, altitude]", "state.features[1]: state 'S_orig' names unknown feature 'altitude'"),
    ("bad=study:/nonexistent/S_orig", "bad: policy reference 'study:/nonexistent/S_orig': /nonexistent/result.json "
                                      "does not exist"),
])
def test_validation_names_the_field(override, message):
    with pytest.raises(ConfigError) as err:
        validate_reward_study(load_config(QUICK, [override]))
    assert message in str(err.value)


@pytest.mark.parametrize("override, message", [
    ("good=best", "good: policy reference 'best': unknown form"),
    ("bad=train:best", "good and bad are the same policy 'train:best'"),
    ("rewards.1.name=f", "rewards[1].name: duplicate reward name 'f'"),
    ("policies.worst.train={n_steps: 10}", "policies.worst.train: n_steps_per_epoch must be <= n_steps"),
    ("selection.metric=auc", "selection.metric"),
])
def test_config_rejects(override, message):
    with pytest.raises(ConfigError) as err:
        load_config(QUICK, [override])
    assert message in str(err.value)


def test_empty_state_means_every_base_feature(dataset):
    cfg = load_config(QUICK, ["state={name: S_all}", "rewards=[{name: all}, {name: goal, weights: {goal: 2.0}}]"])
    plan = plan_reward_study(cfg, dataset)
    assert plan.space.name == "S_all" and plan.space.columns == ["a", "b", "c"]
    np.testing.assert_allclose(plan.rewards["goal"].relabel(dataset), 2 * dataset.frame["r.goal"].to_numpy())
    np.testing.assert_allclose(plan.policy_reward.relabel(dataset), dataset.frame[["r.progress", "r.cost", "r.goal"]].sum(axis=1))


def test_episode_subset_takes_whole_episodes(dataset):
    mask = episode_subset(dataset, 0.5, [0, 1])  # 2 episodes of 3 and 4 rows: one of them, whole
    episodes = dataset.frame["episode"].to_numpy()
    assert mask.sum() in (3, 4) and len(set(episodes[mask])) == 1
    assert episode_subset(dataset, 1.0, [0]).all()
    assert episode_subset(dataset, 0.01, [0]).sum() in (3, 4)  # at least one episode


class FakeFQE:
    """Q(s, a) = 10 a + s_0; its policy's action is given by the wrapped policy."""

    def __init__(self, policy):
        self.policy = policy

    def predict(self, x):
        return self.policy.predict(x)

    def predict_value(self, x, a):
        return 10.0 * np.asarray(a, dtype=np.float64) + x[:, 0]


def test_policy_values_average_q_over_actions_for_the_random_policy():
    obs = np.array([[0.0, 1.0], [5.0, 1.0]], np.float32)
    random_policy = ProjectedPolicy(RandomPolicy(4, seed=0), np.arange(0))
    np.testing.assert_allclose(policy_values(FakeFQE(random_policy), random_policy, obs), [15.0, 20.0])  # 10 * 1.5 + s_0

    class Always2:
        impl = observation_scaler = None

        def predict(self, x):
            return np.full(len(x), 2)

    greedy = Always2()
    greedy.impl = greedy
    policy = ProjectedPolicy(greedy, np.arange(2))
    np.testing.assert_allclose(policy_values(FakeFQE(policy), policy, obs), [20.0, 25.0])


def test_policy_order_warning_only_when_the_good_policy_is_not_better():
    from rlformulate.studies.reward.report import policy_order_warning

    def policies(good, bad):
        return {"good": {"ground_truth": {"return_mean": good}}, "bad": {"ground_truth": {"return_mean": bad}}}

    assert policy_order_warning(policies(10.0, -5.0)) is None
    assert "not better than the bad one" in policy_order_warning(policies(-5.0, 10.0))
    assert policy_order_warning(policies(3.0, 3.0)) is not None
    assert policy_order_warning({"good": {"ground_truth": None}, "bad": {}}) is None  # no rollouts: nothing to say
