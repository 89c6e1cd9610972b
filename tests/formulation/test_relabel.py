"""Relabelling real Lunar Lander rollouts with the reward study's candidates (configs/lunarlander/reward.quick.yaml)."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rlformulate import load_config
from rlformulate.config.sections import TableSchemaConfig
from rlformulate.data.table import LoggedDataset, fingerprint_frame, validate_frame
from rlformulate.envs.lunarlander import (
    FEATURES,
    REWARD_COMPONENTS,
    heuristic_action,
    make_env,
)
from rlformulate.formulation.rewards import build_reward

CONFIG = Path(__file__).resolve().parents[2] / "configs/lunarlander/reward.quick.yaml"


@pytest.fixture(scope="module")
def rollouts():
    """Two random episodes (they crash: -100) and two heuristic ones (they land: +100), logged row by row."""
    env = make_env(seed=0, max_episode_steps=600)
    rng = np.random.default_rng(0)
    rows, comps = [], []
    for ep, expert in enumerate([False, False, True, True]):
        obs, _ = env.reset(seed=100 + ep)
        for t in range(10_000):
            a = heuristic_action(env, obs) if expert else int(rng.integers(4))
            nxt, r, term, trunc, info = env.step(a)
            c = info["reward_components"]
            rows.append({"episode": ep, "step": t, **dict(zip(FEATURES, map(float, obs))), "action": a, "env_reward": r,
                         **{f"r.{k}": c[k] for k in REWARD_COMPONENTS}, "terminal": term, "truncated": trunc})
            comps.append(c)
            obs = nxt
            if term or trunc:
                break
    env.close()
    frame = pd.DataFrame(rows)
    schema = TableSchemaConfig(features={"state": list(FEATURES)}, reward_components=list(REWARD_COMPONENTS),
                               action_size=4, propensity=None, behavior_policy=None)
    validate_frame(frame, schema, "rollouts")
    return LoggedDataset(frame, schema, Path("rollouts.parquet"), fingerprint_frame(frame, schema)), comps


def _rewards():
    cfg = load_config(CONFIG)
    return {r.name: build_reward(r, list(REWARD_COMPONENTS)) for r in cfg.rewards}


def test_the_episodes_end_in_both_terminal_rewards(rollouts):
    dataset, _ = rollouts
    ends = dataset.frame.loc[dataset.frame["terminal"], "r.terminal"].tolist()
    assert ends[:2] == [-100.0, -100.0] and ends[2:] == [100.0, 100.0]


def test_f_equals_the_environment_reward(rollouts):
    dataset, _ = rollouts
    f = _rewards()["f"]
    np.testing.assert_allclose(f.relabel(dataset), dataset.frame["env_reward"].to_numpy(), atol=1e-5, rtol=0)
    default = build_reward(load_config(CONFIG).policy_reward, list(REWARD_COMPONENTS))  # weights omitted: all 1
    np.testing.assert_allclose(default.relabel(dataset), dataset.frame["env_reward"].to_numpy(), atol=1e-5, rtol=0)


def test_candidates_are_the_hand_computed_component_sums(rollouts):
    dataset, comps = rollouts
    rewards = _rewards()
    assert list(rewards) == ["f", "f_r1", "f_r2", "f_r3"]
    expected = {
        "f_r1": [c["terminal"] for c in comps],
        "f_r2": [c["fuel"] + c["terminal"] for c in comps],
        "f_r3": [c["state_shaping"] + c["terminal"] for c in comps],
    }
    for name, values in expected.items():
        np.testing.assert_allclose(rewards[name].relabel(dataset), values, atol=1e-12, rtol=0, err_msg=name)
    # online, the same function of info["reward_components"] gives the same numbers
    for name, fn in rewards.items():
        online = [fn.of_components(c) for c in comps]
        np.testing.assert_allclose(fn.relabel(dataset), online, atol=1e-12, rtol=0, err_msg=name)
    # f_r1 is nonzero only on terminating steps; fuel never exceeds the main engine's 0.3
    assert np.count_nonzero(rewards["f_r1"].relabel(dataset)) == 4
    assert np.all((rewards["f_r2"].relabel(dataset) - rewards["f_r1"].relabel(dataset)) >= -0.3)


def test_relabel_is_a_pure_function_of_the_rows(rollouts):
    dataset, _ = rollouts
    f = _rewards()["f_r3"]
    order = np.random.default_rng(1).permutation(dataset.n_transitions)
    shuffled = LoggedDataset(dataset.frame.iloc[order].reset_index(drop=True), dataset.schema, dataset.path,
                             dataset.fingerprint)
    np.testing.assert_array_equal(f.relabel(shuffled), f.relabel(dataset)[order])
