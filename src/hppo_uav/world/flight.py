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

    @property
    def steps(self) -> int:
        return len(self.positions_m) - 1

    @property
    def path_length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.positions_m, axis=0), axis=1).sum())

    @property
    def flight_time_s(self) -> float:
        return self.steps * self.dt_s
