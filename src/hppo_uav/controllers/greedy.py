"""The reactive baseline: an artificial potential field that steers at the target, pushed off by
the rays and the arena walls.

It reads only the agent's observation (the paper's 14 numbers or the rich variant), so it is what a
practitioner would try first with the same sensors and no learning (``hppo-uav evaluate --algo
reactive``, ``--controller greedy`` in demo and render). Its gains were chosen among four settings
on training layouts (seeds 0-299 of paper-5, never the test seeds); see docs/baselines.md.
"""

from __future__ import annotations

import numpy as np

from hppo_uav.world.config import WorldConfig


class GreedyAvoidController:
    """Potential-field steering: attraction to the target bearing, repulsion from short rays and
    from the arena walls; slow down when something is close ahead."""

    def __init__(self, config: WorldConfig, repulsion: float = 1.5, wall_margin: float = 0.06) -> None:
        self.config = config
        self.repulsion = repulsion
        self.wall_margin = wall_margin
        off = config.ray_offsets_rad
        self._ray_dir = np.stack([np.cos(off), np.sin(off)], axis=1)  # body frame
        self._front = np.abs(off) <= np.pi / 3 + 1e-9
        layout = config.observation_layout()
        self._rays = layout["rays"]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        rays = obs[:, self._rays]
        phi = self.config.read_angle(obs, "bearing")
        heading = self.config.read_angle(obs, "heading")
        want = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        push = ((1.0 - rays) ** 2)[:, :, None] * self._ray_dir[None]
        want -= self.repulsion * push.sum(axis=1)
        # Walls, in the world frame, rotated into the body frame.
        m = self.wall_margin
        wall = np.zeros_like(want)
        wall[:, 0] = np.clip((m - obs[:, 0]) / m, 0, None) - np.clip((obs[:, 0] - (1 - m)) / m, 0, None)
        wall[:, 1] = np.clip((m - obs[:, 1]) / m, 0, None) - np.clip((obs[:, 1] - (1 - m)) / m, 0, None)
        c, s = np.cos(heading), np.sin(heading)
        want[:, 0] += 3.0 * (c * wall[:, 0] + s * wall[:, 1])
        want[:, 1] += 3.0 * (-s * wall[:, 0] + c * wall[:, 1])
        turn = np.arctan2(want[:, 1], want[:, 0])
        omega_cmd = turn / max(self.config.max_turn_rate_rad_s * self.config.dt_s, 1e-9)
        close_ahead = rays[:, self._front].min(axis=1) < 0.35
        accel = np.where(close_ahead | (np.abs(turn) > 0.6), -1.0, 1.0)
        return np.clip(np.stack([accel, omega_cmd], axis=1), -1.0, 1.0)
