"""The single environment, registered as ``hppo_uav/Maneuver-v0``: a batch of one."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from hppo_uav.envs.vector import ManeuverVectorEnv
from hppo_uav.errors import UserError
from hppo_uav.world.config import WorldConfig
from hppo_uav.world.flight import Flight
from hppo_uav.world.physics import EVENT_NAMES, TERM_NAMES
from hppo_uav.world.polygons import unpack_polygons
from hppo_uav.world.scenario import Scenario


class ManeuverEnv(gym.Env):
    """One UAV flying to a target past static and moving threats (paper sections 2 and 4).

    Same arguments as ``ManeuverVectorEnv`` (less ``num_envs``), plus ``render_mode="rgb_array"``.
    ``info`` carries ``event`` (``"none"``, ``"arrival"``, ``"collision"``, ``"out_of_bounds"``,
    ``"timeout"``), ``reward_terms`` (unweighted R_app, R_safe, R_mot, R_p, R_s), ``cost``,
    ``clearance_m`` and ``is_success``. ``flight()`` returns the episode so far as a ``Flight``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | Scenario = "paper-5", config: WorldConfig | dict[str, Any] | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.batch = ManeuverVectorEnv(1, scenario, config, autoreset_mode=AutoresetMode.DISABLED, **overrides)
        self.config = self.batch.config
        self.scenario = self.batch.scenario
        self.observation_space = self.batch.single_observation_space
        self.action_space = self.batch.single_action_space
        self._history: dict[str, list] = {}
        self._event = "none"
        self._ray_slots = self.config.observation_layout()["rays"]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.batch.set_rng(0, self.np_random)
        obs, _ = self.batch.reset(options={"reset_mask": np.ones(1, dtype=bool)})
        self._history = {"pos": [], "heading": [], "speed": [], "threats": [], "reward": [], "rays": [],
                         "terms": [], "action": []}
        self._event = "none"
        self._record(obs[0])
        return obs[0], {}

    def step(self, action):
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise UserError(f"action must be 2 numbers (shape (2,)), got {action!r}") from None
        if action.shape != (2,):
            raise UserError(f"action must have shape (2,) (acceleration, turn rate), got shape {action.shape}")
        action = action.reshape(1, 2)
        obs, reward, terminated, truncated, info = self.batch.step(action)
        self._record(obs[0], float(reward[0]), [info["reward_terms"][name][0] for name in TERM_NAMES], action[0])
        one = {
            "event": EVENT_NAMES[int(info["event"][0])],
            "reward_terms": {name: float(info["reward_terms"][name][0]) for name in TERM_NAMES},
            "cost": float(info["cost"][0]),
            "clearance_m": float(info["clearance_m"][0]),
            "is_success": bool(info["is_success"][0]),
        }
        self._event = one["event"]
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), one

    def _record(self, obs: np.ndarray, reward: float | None = None, terms: list | None = None,
                action: np.ndarray | None = None) -> None:
        b, h = self.batch, self._history
        h["pos"].append(b.pos[0].copy())
        h["heading"].append(float(b.heading[0]))
        h["speed"].append(float(b.speed[0]))
        h["threats"].append(b.threat_pos[0].copy())
        h["rays"].append(obs[self._ray_slots].copy())
        if reward is not None:
            h["reward"].append(reward)
            h["terms"].append(terms)
            h["action"].append(action.copy())

    def flight(self) -> Flight:
        """The current episode, from its reset to now."""
        if not self._history:
            raise gym.error.ResetNeeded("call reset() before flight()")
        b, h = self.batch, self._history
        keep = b.threat_radius[0] > 0
        return Flight(
            arena_length_m=self.scenario.arena.length_m,
            arena_width_m=self.scenario.arena.width_m,
            target_xy_m=b.target[0].copy(),
            arrival_radius_m=self.config.arrival_radius_m,
            positions_m=np.array(h["pos"]),
            headings_rad=np.array(h["heading"]),
            speeds_mps=np.array(h["speed"]),
            threat_xy_m=np.array(h["threats"])[:, keep],
            threat_radius_m=b.threat_radius[0][keep].copy(),
            threat_moving=(np.linalg.norm(b.threat_vel[0], axis=1) > 0)[keep],
            rewards=np.array(h["reward"]),
            event=self._event,
            dt_s=self.config.dt_s,
            name=self.scenario.name,
            ray_fractions=np.array(h["rays"], dtype=np.float64),
            ray_offsets_rad=self.config.ray_offsets_rad,
            detection_range_m=self.config.detection_range_m,
            reward_terms=np.array(h["terms"], dtype=np.float64).reshape(-1, len(TERM_NAMES)),
            reward_weights=np.array(self.config.reward.weight_vector(), dtype=np.float64),
            actions=np.array(h["action"], dtype=np.float64).reshape(-1, 2),
            polygons=tuple(unpack_polygons(*(a[0] for a in b.state.polygons))),
        )

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from hppo_uav.viz.render import frame_rgb

        return frame_rgb(self.flight())
