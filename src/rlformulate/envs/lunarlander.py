"""Lunar Lander (gymnasium ``LunarLander-v3``, discrete) with its reward split into parts.

The environment's per-step reward (gymnasium 1.0.0, ``envs/box2d/lunar_lander.py``) is

    reward = (shaping_t - shaping_{t-1}) - 0.30 * main_power - 0.03 * side_power

where ``shaping = -100*|pos| - 100*|vel| - 100*|angle| + 10*left_leg + 10*right_leg``.
On a terminating step (crash, ``|x| >= 1`` or coming to rest) the env *replaces* that
reward with -100 or +100. The paper's three reward components are therefore:

- ``state_shaping``: the shaping difference (0 on a terminating step),
- ``fuel``: the engine cost, -0.30 for the main engine, -0.03 for a side engine
  (0 on a terminating step),
- ``terminal``: -100 / +100 on a terminating step, 0 otherwise.

They sum to the env reward exactly (same float operations as the env), and always
within 1e-5.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium.envs.box2d.lunar_lander import heuristic

__all__ = [
    "ACTION_SIZE",
    "ENV_ID",
    "FEATURES",
    "REWARD_COMPONENTS",
    "RewardComponentsWrapper",
    "heuristic_action",
    "make_env",
]

ENV_ID = "LunarLander-v3"

#: Observation order of ``LunarLander-v3``.
FEATURES: tuple[str, ...] = (
    "x",
    "y",
    "vx",
    "vy",
    "angle",
    "angular_velocity",
    "left_leg",
    "right_leg",
)

#: Names of the reward components written into ``info["reward_components"]``.
REWARD_COMPONENTS: tuple[str, ...] = ("state_shaping", "fuel", "terminal")

#: Discrete actions: 0 noop, 1 left engine, 2 main engine, 3 right engine.
ACTION_SIZE = 4

#: Fuel cost per action, as subtracted by the env (main engine 0.30, side engines 0.03).
_FUEL_COST: dict[int, float] = {0: 0.0, 1: 0.03, 2: 0.30, 3: 0.03}


class RewardComponentsWrapper(gymnasium.Wrapper):
    """Adds ``info["reward_components"]`` (``state_shaping``, ``fuel``, ``terminal``).

    ``state_shaping`` is read from ``env.unwrapped.prev_shaping`` before and after the
    step, so it is the env's own float64 value rather than a recomputation from the
    float32 observation. ``reset()`` already primes ``prev_shaping`` (the env takes one
    noop step inside ``reset``), so the first step's shaping difference is well defined.
    """

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        if not isinstance(env.action_space, gymnasium.spaces.Discrete):
            raise ValueError(
                "RewardComponentsWrapper needs the discrete LunarLander "
                f"(continuous=False); got action space {env.action_space}"
            )

    def step(
        self, action: Any
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        lander = self.env.unwrapped
        prev_shaping = lander.prev_shaping
        if prev_shaping is None:
            raise RuntimeError("step() before reset(): call env.reset(seed=...) first")
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated:
            # The env replaces the shaping and fuel terms with -100 or +100.
            components = {
                "state_shaping": 0.0,
                "fuel": 0.0,
                "terminal": float(reward),
            }
        else:
            components = {
                "state_shaping": float(lander.prev_shaping - prev_shaping),
                "fuel": -_FUEL_COST[int(action)],
                "terminal": 0.0,
            }
        info = dict(info)
        info["reward_components"] = components
        return obs, reward, terminated, truncated, info


def make_env(seed: int | None = None, max_episode_steps: int = 1000) -> gymnasium.Env:
    """Builds ``LunarLander-v3`` (discrete) with a time limit and reward components.

    Args:
        seed: Seeds the action space only (for ``action_space.sample()``). Episodes are
            seeded by the caller through ``env.reset(seed=...)``; nothing global is set.
        max_episode_steps: Time limit; the step that reaches it reports ``truncated``.

    Returns:
        ``RewardComponentsWrapper(TimeLimit(... LunarLander ...))``.
    """
    env = RewardComponentsWrapper(
        gymnasium.make(ENV_ID, max_episode_steps=max_episode_steps)
    )
    if seed is not None:
        env.action_space.seed(seed)
    return env


def heuristic_action(env: gymnasium.Env, obs: np.ndarray) -> int:
    """Action of gymnasium's built-in expert controller for the given observation.

    Args:
        env: Any (wrapped) LunarLander env; only ``env.unwrapped.continuous`` is read.
        obs: Observation, shape ``(8,)``.
    """
    return int(heuristic(env.unwrapped, obs))
