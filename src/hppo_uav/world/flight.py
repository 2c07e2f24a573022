"""A recorded flight: plain arrays that pictures, metrics and tests read (no simulator needed)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Flight:
    """One episode, step by step. Row t of the arrays is the state after t steps (row 0: reset)."""

    arena_length_m: float
    arena_width_m: float
    target_xy_m: np.ndarray
    """(2,) target position."""
    arrival_radius_m: float
    positions_m: np.ndarray
    """(T + 1, 2) UAV positions."""
    headings_rad: np.ndarray
    """(T + 1,) UAV headings."""
    speeds_mps: np.ndarray
    """(T + 1,) UAV speeds."""
    threat_xy_m: np.ndarray
    """(T + 1, K, 2) threat centres (static ones do not move)."""
    threat_radius_m: np.ndarray
    """(K,) threat radii."""
    threat_moving: np.ndarray
    """(K,) True for moving threats."""
    rewards: np.ndarray
    """(T,) reward of each step."""
    event: str = "none"
    """How the episode ended: arrival, collision, out_of_bounds, timeout (none: still running)."""
    dt_s: float = 1.0
    name: str = ""
    # What the UAV sensed and was paid, step by step (None for a flight made without a simulator).
    ray_fractions: np.ndarray | None = None
    """(T + 1, n_rays) each ray's reading over the detection range, as the observation holds it
    (1: nothing within range); row t is what the controller saw before its decision at step t."""
    ray_offsets_rad: np.ndarray | None = None
    """(n_rays,) ray directions relative to the heading, counter-clockwise positive."""
    detection_range_m: float = float("nan")
    reward_terms: np.ndarray | None = None
    """(T, 5) unweighted reward terms (R_app, R_safe, R_mot, R_p, R_s) of each step, from ``info``."""
    reward_weights: np.ndarray | None = None
    """(5,) the weights epsilon_1..epsilon_5 the reward of a step sums the terms with."""
    actions: np.ndarray | None = None
    """(T, 2) the actions in [-1, 1] the controller chose (acceleration, turn rate commands)."""
    # H-PPO's high level (set by ``rollout.fly`` for a controller that has sub-goals).
    subgoal_xy_m: np.ndarray | None = None
    """(T, 2) the sub-goal the low level flew to at each step."""
    subgoal_step: np.ndarray | None = None
    """(T,) steps into the sub-goal's interval at each step (0: the high level chose it then)."""
    subgoal_interval: int = 0
    """M, the longest interval of one sub-goal in steps (0: no sub-goals)."""
    polygons: tuple = ()
    """The static polygon threats, each (shell, holes): vertex rings (open, in metres)."""

    @property
    def steps(self) -> int:
        return len(self.positions_m) - 1

    @property
    def path_length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.positions_m, axis=0), axis=1).sum())

    @property
    def flight_time_s(self) -> float:
        return self.steps * self.dt_s
