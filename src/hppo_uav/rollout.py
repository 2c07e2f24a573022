"""Fly a controller through the single environment and record the flight."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.world.flight import Flight

Controller = Callable[[np.ndarray], np.ndarray]
"""Maps a batch of observations (N, D) to actions (N, 2) in [-1, 1]."""


def fly(env: ManeuverEnv, controller: Controller, seed: int | None = None,
        decision_times: list[float] | None = None) -> Flight:
    """Reset env with seed (and the controller, if it has ``reset()``), fly controller until the
    episode ends, return the recorded flight.
    If ``decision_times`` is given, the wall time of each controller call is appended to it (s).
    A controller with ``current_subgoal()`` (H-PPO) has its sub-goal of each step recorded in the flight."""
    obs, _ = env.reset(seed=seed)
    reset = getattr(controller, "reset", None)
    if reset is not None:  # stateful controllers (H-PPO's sub-goal) start each episode afresh
        reset()
    current_subgoal = getattr(controller, "current_subgoal", None)
    goals: list[np.ndarray] = []
    goal_steps: list[int] = []
    interval = 0
    while True:
        t0 = time.perf_counter()
        action = np.asarray(controller(obs[None, :]), dtype=np.float64)[0]
        if decision_times is not None:
            decision_times.append(time.perf_counter() - t0)
        subgoal = current_subgoal() if current_subgoal is not None else None
        if subgoal is not None:
            goals.append(subgoal[0])
            goal_steps.append(subgoal[1])
            interval = subgoal[2]
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            flight = env.flight()
            if goals:
                flight = dataclasses.replace(flight, subgoal_xy_m=np.array(goals).reshape(-1, 2),
                                             subgoal_step=np.array(goal_steps, dtype=np.int64),
                                             subgoal_interval=int(interval))
            return flight
