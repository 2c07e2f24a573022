"""hppo-uav: UAV maneuvering past static and moving threats, and hierarchical PPO to fly it.

``import hppo_uav`` registers ``hppo_uav/Maneuver-v0`` with Gymnasium.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.envs.vector import ManeuverVectorEnv
from hppo_uav.world.config import RewardConfig, WorldConfig
from hppo_uav.world.physics import EVENT_NAMES, TERM_NAMES
from hppo_uav.world.scenario import PRESETS, FixedMap, GeneratorSpec, PolygonThreat, Threat, load_scenario

__version__ = "0.1.0"
ENV_ID = "hppo_uav/Maneuver-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="hppo_uav.envs.single:ManeuverEnv",
        vector_entry_point="hppo_uav.envs.vector:ManeuverVectorEnv",
        disable_env_checker=False,
    )


def make_vec_env(num_envs: int, scenario: Any = "paper-5", seed: int | None = None, **kwargs: Any) -> ManeuverVectorEnv:
    """A batched environment with Gymnasium's vector API and autoreset (NEXT_STEP by default).

    ``seed`` seeds the first ``reset()`` (sub-env i gets seed + i); other keyword arguments are
    those of ``ManeuverVectorEnv`` (``config``, ``autoreset_mode``, world-config overrides).
    """
    return ManeuverVectorEnv(num_envs, scenario, seed=seed, **kwargs)


def make_sb3_vec_env(num_envs: int, scenario: Any = "paper-5", seed: int | None = None, **kwargs: Any):
    """The batched environment as a Stable-Baselines3 ``VecEnv`` (imports SB3 and torch)."""
    from hppo_uav.envs.sb3 import SB3VecEnv

    return SB3VecEnv(ManeuverVectorEnv(num_envs, scenario, seed=seed, autoreset_mode="SameStep", **kwargs))


__all__ = [
    "ENV_ID",
    "EVENT_NAMES",
    "PRESETS",
    "TERM_NAMES",
    "FixedMap",
    "GeneratorSpec",
    "ManeuverEnv",
    "ManeuverVectorEnv",
    "PolygonThreat",
    "RewardConfig",
    "Threat",
    "WorldConfig",
    "load_scenario",
    "make_sb3_vec_env",
    "make_vec_env",
]
