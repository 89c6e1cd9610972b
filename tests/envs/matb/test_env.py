"""``rlformulate/MATB-v0``: API, spaces, reward components, determinism, sessions."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rlformulate.envs import matb
from rlformulate.envs.matb import (
    FEATURE_GROUPS,
    FEATURES,
    R1_WEIGHTS,
    R2_WEIGHTS,
    REWARD_COMPONENTS,
    MATBEnv,
    r3_weights,
    rule_based_action,
)
from rlformulate.envs.matb.rewards import weighted_sum


def _session(env, seed, policy, options=None):
    obs, info = env.reset(seed=seed, options=options)
    steps = [(obs, None, None, info)]
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        steps.append((obs, r, (term, trunc), info))
        if term or trunc:
            return steps


def test_registered_and_env_checker_passes():
    env = gymnasium.make("rlformulate/MATB-v0", schedule=[("OL", 30), ("UL", 30)])
    assert env.spec.id == matb.ENV_ID
    check_env(env.unwrapped)
    matb._register()  # registering again is harmless


def test_feature_names_match_the_box_and_groups_partition_them():
    env = MATBEnv()
    assert env.observation_space.shape == (len(FEATURES),) == (60,)
    assert env.observation_space.dtype == np.float32
    assert [f for group in FEATURE_GROUPS.values() for f in group] == list(FEATURES)
    assert {k: len(v) for k, v in FEATURE_GROUPS.items()} == {"task": 33, "physio": 21, "wl": 6}
    assert env.feature_groups == FEATURE_GROUPS and env.feature_names == FEATURES
    assert len(set(FEATURES)) == len(FEATURES)
    assert env.action_space.n == 5 and matb.ACTION_MEANINGS == ("none", "sysmon", "tracking", "resman", "comm")


def test_reward_is_r3_of_the_components_and_signs_hold():
    assert REWARD_COMPONENTS == tuple(R1_WEIGHTS) + tuple(R2_WEIGHTS)
    env = MATBEnv(schedule=[("OL", 120), ("UL", 60)], participant=3, reward_pq=(0.7, 1.3))
    rng = np.random.default_rng(0)
    steps = _session(env, 5, lambda obs: int(rng.integers(5)))
    for _, r, _, info in steps[1:]:
        comp = info["reward_components"]
        assert tuple(comp) == REWARD_COMPONENTS
        assert r == pytest.approx(weighted_sum(comp, r3_weights(0.7, 1.3)))
        assert r == pytest.approx(0.7 * weighted_sum(comp, R1_WEIGHTS) + 1.3 * weighted_sum(comp, R2_WEIGHTS))
        assert all(comp[c] <= 0 for c in R1_WEIGHTS) and all(comp[c] >= 0 for c in R2_WEIGHTS)
        assert comp["automation_on"] + comp["no_automation"] == pytest.approx(-5.0 if comp["automation_on"] else 5.0)
        assert -comp["human_idle"] + comp["human_active"] == pytest.approx(5.0)
        assert comp["resman_in_range"] <= 10.0


def test_automation_terms_follow_the_action():
    env = MATBEnv(schedule=[("NL", 10)])
    env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    assert info["reward_components"]["no_automation"] == 5.0 and info["reward_components"]["automation_on"] == 0.0
    obs, _, _, trunc, info = env.step(2)
    assert info["reward_components"]["automation_on"] == -5.0 and trunc
    assert obs[FEATURES.index("auto_tracking")] == 1.0 and obs[FEATURES.index("auto_sysmon")] == 0.0


def test_truncates_at_the_end_of_the_schedule():
    env = MATBEnv(schedule=[("OL", 60), ("NL", 30)])
    steps = _session(env, 0, lambda obs: 0)
    assert len(steps) - 1 == 18  # 90 s / 5 s
    assert [s[2] for s in steps[1:]].count((False, True)) == 1 and steps[-1][2] == (False, True)
    assert steps[-1][3]["t_s"] == 90.0
    assert [s[3]["condition"] for s in steps[1:]] == ["OL"] * 12 + ["NL"] * 6


def test_deterministic_under_a_seed():
    env_a, env_b = MATBEnv(schedule=[("OL", 150)]), MATBEnv(schedule=[("OL", 150)])
    a = _session(env_a, 11, rule_based_action)
    b = _session(env_b, 11, rule_based_action)
    np.testing.assert_array_equal(np.stack([s[0] for s in a]), np.stack([s[0] for s in b]))
    assert [s[1] for s in a] == [s[1] for s in b]
    c = _session(env_a, 12, rule_based_action)
    assert not np.array_equal(np.stack([s[0] for s in a]), np.stack([s[0] for s in c]))


def test_participant_option_fixes_the_person():
    env = MATBEnv(schedule=[("UL", 30)])
    _, i1 = env.reset(seed=1, options={"participant": 7})
    hr1 = env.person.hr_base
    _, i2 = env.reset(seed=2, options={"participant": 7})
    assert i1["participant"] == i2["participant"] == 7 and env.person.hr_base == hr1
    _, i3 = env.reset(seed=3)
    assert i3["participant"] != 7
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(seed=0, options={"participants": 1})


def test_invalid_action_and_step_before_reset_speak_to_the_user():
    env = MATBEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="Discrete"):
        env.step(5)


def test_sysmon_automation_leaves_no_misses_in_overload():
    env = MATBEnv(schedule=[("OL", 450)], participant=0)
    steps = _session(env, 0, lambda obs: 1)
    perf = [s[3]["performance"] for s in steps[1:]]
    assert sum(p["sysmon_misses"] for p in perf) == 0 and sum(p["sysmon_hits"] for p in perf) == 0
    assert sum(p["sysmon_auto_fixes"] for p in perf) >= 60  # 34 + 34 scheduled


def test_rule_based_session_runs_and_workload_estimate_orders_conditions():
    env = matb.make_env()
    steps = _session(env, 0, lambda obs: rule_based_action(env))
    assert len(steps) - 1 == matb.SESSION_STEPS
    i = FEATURES.index("wl_overall")
    by_cond = {}
    for obs, _, _, info in steps[1:]:
        by_cond.setdefault(info["condition"], []).append(obs[i])
    m = {k: float(np.mean(v)) for k, v in by_cond.items()}
    assert m["UL"] < m["NL"] < m["OL"]
    # one participant; RB over the README's 19 gives 20.9 / 31.5 / 38.0 (the study's 18-19 / 27-34 / 33-39)
    assert 16 <= m["UL"] <= 22 and 25 <= m["NL"] <= 34 and 30 <= m["OL"] <= 40
    actions = [rule_based_action(s[0]) for s in steps[1:]]
    assert any(a > 0 for a in actions)
