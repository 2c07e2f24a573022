"""Fly a controller through the single environment and record the flight."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.world.flight import Flight

Controller = Callable[[np.ndarray], np.ndarray]
"""Maps a batch of observations (N, D) to actions (N, 2) in [-1, 1]."""


def fly(env: ManeuverEnv, controller: Controller, seed: int | None = None) -> Flight:
    """Reset env with seed, fly controller until the episode ends, return the recorded flight."""
    obs, _ = env.reset(seed=seed)
    while True:
        action = np.asarray(controller(obs[None, :]), dtype=np.float64)[0]
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            return env.flight()
