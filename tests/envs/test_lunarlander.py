"""Reward decomposition of LunarLander-v3 against the env's own reward and hand formulas."""

import numpy as np
import pytest

from rlformulate.envs.lunarlander import (
    FEATURES,
    REWARD_COMPONENTS,
    heuristic_action,
    make_env,
)


def _shaping(obs: np.ndarray) -> float:
    """The env's shaping potential, recomputed from the (float32) observation."""
    x, y, vx, vy, angle, _, left, right = (float(v) for v in obs)
    return (
        -100 * np.hypot(x, y) - 100 * np.hypot(vx, vy) - 100 * abs(angle) + 10 * left + 10 * right
    )


def _rollout(env, seed: int, policy: str, rng: np.random.Generator) -> list[dict]:
    obs, _ = env.reset(seed=seed)
    steps = []
    while True:
        action = heuristic_action(env, obs) if policy == "heuristic" else int(rng.integers(4))
        next_obs, reward, terminated, truncated, info = env.step(action)
        steps.append(
            dict(obs=obs, next_obs=next_obs, action=action, reward=float(reward),
                 terminated=terminated, truncated=truncated, comps=info["reward_components"])
        )
        obs = next_obs
        if terminated or truncated:
            return steps


@pytest.fixture(scope="module")
def rollouts() -> list[list[dict]]:
    env = make_env()
    rng = np.random.default_rng(0)
    episodes = [_rollout(env, seed, policy, rng) for policy in ("random", "heuristic") for seed in range(6)]
    env.close()
    return episodes


def test_constants_match_env():
    env = make_env()
    assert env.observation_space.shape == (len(FEATURES),)
    assert env.action_space.n == 4
    assert REWARD_COMPONENTS == ("state_shaping", "fuel", "terminal")


def test_components_sum_to_reward_every_step(rollouts):
    n = 0
    for episode in rollouts:
        for s in episode:
            assert set(s["comps"]) == set(REWARD_COMPONENTS)
            assert abs(sum(s["comps"].values()) - s["reward"]) <= 1e-5
            n += 1
    assert n > 1000


def test_terminal_step_is_plus_or_minus_100_only(rollouts):
    finals = set()
    for episode in rollouts:
        last = episode[-1]
        assert last["terminated"]
        assert last["comps"] == {"state_shaping": 0.0, "fuel": 0.0, "terminal": last["reward"]}
        finals.add(last["reward"])
        for s in episode[:-1]:
            assert s["comps"]["terminal"] == 0.0
    # random actions crash, the heuristic lands and comes to rest
    assert finals == {-100.0, 100.0}


def test_fuel_and_shaping_match_hand_formulas(rollouts):
    fuel_of_action = {0: 0.0, 1: -0.03, 2: -0.30, 3: -0.03}
    for episode in rollouts:
        for s in episode[:-1]:
            assert s["comps"]["fuel"] == fuel_of_action[s["action"]]
            expected = _shaping(s["next_obs"]) - _shaping(s["obs"])
            # the env's shaping is float64; the observation only float32
            assert s["comps"]["state_shaping"] == pytest.approx(expected, abs=1e-3)


def test_truncated_step_keeps_shaping_and_fuel():
    env = make_env(max_episode_steps=40)
    obs, _ = env.reset(seed=3)
    for t in range(40):
        obs, reward, terminated, truncated, info = env.step(2)  # main engine: hovers, no landing
        assert not terminated
        assert truncated == (t == 39)
    c = info["reward_components"]
    assert c["terminal"] == 0.0 and c["fuel"] == -0.30
    assert c["state_shaping"] + c["fuel"] == pytest.approx(reward, abs=1e-12)


def test_heuristic_lands_well(rollouts):
    returns = [sum(s["reward"] for s in ep) for ep in rollouts[6:]]
    assert np.mean(returns) > 200
