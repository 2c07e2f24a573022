"""Sub-goals of H-PPO (paper section 3.3): what the high level's action means, what the low level
sees of its sub-goal, and the low level's reward for flying to it.

Everything here reads the agent's observation only (own position, speed, heading and the target
are in it), so the trained policy and the trainer share one implementation and a deployed policy
needs no simulator state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hppo_uav.world.config import TERM_NAMES, WorldConfig

SUBGOAL_FEATURES = 4
"""Appended to the observation for the low level: sub-goal forward and left offsets in the UAV's
frame (over max_range_m), its distance (over max_range_m), and the share of the interval left."""


@dataclass
class SubgoalConfig:
    """How the high level's 2-D action in [-1, 1] becomes a sub-goal, and when an interval ends."""

    interval: int = 20
    """M: the high level decides every M steps at most (paper Table 2)."""
    min_range_m: float = 40.0
    """Nearest sub-goal distance from the UAV (the paper gives none; bounded sub-goals, HIRO-style)."""
    max_range_m: float = 200.0
    """Farthest sub-goal distance: the detection range L, i.e. no farther than the UAV can see."""
    max_angle_deg: float = 120.0
    """Sub-goal direction: the bearing to the target plus up to this angle either side. Action 0
    points straight at the target, so an untrained high level already heads for the goal."""
    cap_at_target: bool = True
    """Never place a sub-goal farther away than the target itself."""
    edge_margin_m: float = 40.0
    """Sub-goals are kept this far inside the arena: one at the edge invites a turn out of bounds."""
    reach_radius_m: float = 20.0
    """A sub-goal is reached when the UAV comes this close (the arrival radius of the target)."""
    low_horizon: str = "flight"
    """What the low level's returns span. "flight": the whole episode, across sub-goals, so a crash
    costs the low level every later reward; "interval": each sub-goal interval is its own episode
    (HAC style), which makes a crash cost little more than one missed sub-goal."""
    reach_bonus: float = 10.0
    """Intrinsic reward to the low level on reaching its sub-goal (HAC / h-baselines style)."""
    subgoal_reward_weight: float = 0.0
    """Weight on the paper's high-level +100 / -10 (sub-goal completed / not). Off by default: at
    1.0 (the paper) and even at 0.1 the bonus outweighs arrival, and the high level learns to set
    easy sub-goals instead of reaching the target; see the ablation in docs/learners.md."""
    completed_reward: float = 100.0
    """Paper's high-level reward for a completed sub-goal."""
    missed_reward: float = -10.0
    """Paper's high-level reward for a sub-goal not completed in its interval."""
    unreachable_penalty: float = -10.0
    """Extra high-level reward when the chosen sub-goal lies inside a threat (plus safety margin)
    at the moment it is chosen: a sub-goal no flight can reach (HIRO's lesson). Training only."""

    def check(self) -> None:
        from hppo_uav.errors import UserError

        if self.interval < 1:
            raise UserError(f"subgoals.interval must be >= 1, got {self.interval}")
        if not 0 < self.min_range_m <= self.max_range_m:
            raise UserError("subgoals: sub-goal ranges need 0 < min_range_m <= max_range_m")
        if not 0 <= self.max_angle_deg <= 180:
            raise UserError(f"subgoals.max_angle_deg must lie in [0, 180], got {self.max_angle_deg}")
        if self.low_horizon not in ("flight", "interval"):
            raise UserError(f"subgoals.low_horizon must be flight or interval, got {self.low_horizon!r}")
        if self.reach_radius_m <= 0:
            raise UserError(f"subgoals.reach_radius_m must be > 0, got {self.reach_radius_m}")


class SubgoalGeometry:
    """Reads positions out of observations and turns high-level actions into sub-goals."""

    def __init__(self, world: WorldConfig, arena_m: tuple[float, float], cfg: SubgoalConfig) -> None:
        self.world, self.cfg = world, cfg
        self.length_m, self.width_m = float(arena_m[0]), float(arena_m[1])
        self._target = world.observation_layout()["target"].start

    def state(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position (N, 2) m, speed (N,) m/s, heading (N,) rad, target (N, 2) m) from observations."""
        obs = np.asarray(obs, np.float64)
        scale = np.array([self.length_m, self.width_m])
        pos = obs[:, 0:2] * scale
        j = self._target
        target = obs[:, j:j + 2] * scale
        return pos, obs[:, 2] * self.world.max_speed_mps, self.world.read_angle(obs, "heading"), target

    def subgoal(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Sub-goal (N, 2) in world metres for high-level actions (N, 2) (clipped to [-1, 1])."""
        cfg = self.cfg
        pos, _, _, target = self.state(obs)
        u = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        to_target = target - pos
        bearing = np.arctan2(to_target[:, 1], to_target[:, 0])
        angle = bearing + u[:, 0] * math.radians(cfg.max_angle_deg)
        dist = cfg.min_range_m + 0.5 * (u[:, 1] + 1.0) * (cfg.max_range_m - cfg.min_range_m)
        if cfg.cap_at_target:
            dist = np.minimum(dist, np.hypot(to_target[:, 0], to_target[:, 1]))
        goal = pos + dist[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        # Inside the margin box, stretched to take in the target: a target near the edge stays a
        # reachable sub-goal.
        m = min(cfg.edge_margin_m, 0.5 * self.length_m, 0.5 * self.width_m)
        goal[:, 0] = np.clip(goal[:, 0], np.minimum(m, target[:, 0]), np.maximum(self.length_m - m, target[:, 0]))
        goal[:, 1] = np.clip(goal[:, 1], np.minimum(m, target[:, 1]), np.maximum(self.width_m - m, target[:, 1]))
        return goal

    def action_for(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The high-level action (N, 2) in [-1, 1] whose sub-goal (:meth:`subgoal`) is ``goal`` (N, 2)
        in metres, where one is (else the nearest in angle and range): how a teacher's waypoint
        becomes the high level's label."""
        cfg = self.cfg
        pos, _, _, target = self.state(obs)
        d = np.asarray(goal, np.float64) - pos
        to_target = target - pos
        off = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(to_target[:, 1], to_target[:, 0])
        off = (off + math.pi) % (2 * math.pi) - math.pi
        u0 = off / max(math.radians(cfg.max_angle_deg), 1e-9)
        span = max(cfg.max_range_m - cfg.min_range_m, 1e-9)
        u1 = 2.0 * (np.hypot(d[:, 0], d[:, 1]) - cfg.min_range_m) / span - 1.0
        return np.clip(np.stack([u0, u1], axis=1), -1.0, 1.0).astype(np.float32)

    def features(self, obs: np.ndarray, goal: np.ndarray, steps_in_interval: np.ndarray) -> np.ndarray:
        """The low level's view of its sub-goal (N, SUBGOAL_FEATURES), float32."""
        pos, _, heading, _ = self.state(obs)
        d = goal - pos
        c, s = np.cos(heading), np.sin(heading)
        r = self.cfg.max_range_m
        out = np.empty((len(obs), SUBGOAL_FEATURES), np.float32)
        out[:, 0] = (c * d[:, 0] + s * d[:, 1]) / r
        out[:, 1] = (-s * d[:, 0] + c * d[:, 1]) / r
        out[:, 2] = np.hypot(d[:, 0], d[:, 1]) / r
        out[:, 3] = 1.0 - np.asarray(steps_in_interval, np.float64) / self.cfg.interval
        return out

    def low_obs(self, obs: np.ndarray, goal: np.ndarray, steps_in_interval: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(obs, np.float32), self.features(obs, goal, steps_in_interval)], axis=1)

    def distance(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        pos = self.state(obs)[0]
        return np.hypot(goal[:, 0] - pos[:, 0], goal[:, 1] - pos[:, 1])

    def low_reward(self, obs: np.ndarray, next_obs: np.ndarray, goal: np.ndarray, terms: np.ndarray,
                   reached: np.ndarray) -> np.ndarray:
        """The paper's low-level reward with the sub-goal in place of the target in R_app and R_mot
        (section 4.3), plus the intrinsic reach bonus. ``terms`` (N, 5) are the world's unweighted
        terms in TERM_NAMES order; safety, threats and outcome are kept as the world gives them."""
        w = self.world.reward.weights
        d0 = self.distance(obs, goal)
        pos1, v1, b1, _ = self.state(next_obs)
        d1 = np.hypot(goal[:, 0] - pos1[:, 0], goal[:, 1] - pos1[:, 1])
        to_goal = np.arctan2(goal[:, 1] - pos1[:, 1], goal[:, 0] - pos1[:, 0])
        r_mot = v1 * np.cos(to_goal - b1)
        r_app = d0 - d1
        col = {name: j for j, name in enumerate(TERM_NAMES)}
        return (w["approach"] * r_app + w["safety"] * terms[:, col["safety"]] + w["motion"] * r_mot
                + w["threats"] * terms[:, col["threats"]] + w["outcome"] * terms[:, col["outcome"]]
                + self.cfg.reach_bonus * reached)


@dataclass(frozen=True)
class SubgoalState:
    """H-PPO's state carried from step to step and across rollouts, one row per env: the open
    sub-goal interval of each env's high level. One record, as a recurrent policy's hidden state
    is: the rollout starts from a snapshot of it (``copy``) and hands the update the record it ends
    with (CleanRL passes ``initial_lstm_state`` the same way). The arrays are written in place
    during a rollout; the record itself is never rebound."""

    goal: np.ndarray
    """(N, 2) each env's current sub-goal, m."""
    k: np.ndarray
    """(N,) int64 steps into its interval."""
    r_high: np.ndarray
    """(N,) world reward gathered so far in the open interval (discounted within it)."""
    open: np.ndarray
    """(N,) bool: the high level has an interval open (a buffer cell added, not yet finished)."""

    TENSOR_NAMES: ClassVar[dict[str, str]] = {"goal": "hier.goal", "k": "hier.k", "r_high": "hier.r_high",
                                              "open": "hier.open"}
    """The checkpoint's tensor of each field."""

    @classmethod
    def zeros(cls, n: int) -> SubgoalState:
        """No interval open in any of n envs."""
        return cls(np.zeros((n, 2)), np.zeros(n, np.int64), np.zeros(n), np.zeros(n, np.bool_))

    def copy(self) -> SubgoalState:
        return SubgoalState(self.goal.copy(), self.k.copy(), self.r_high.copy(), self.open.copy())

    def closed(self) -> SubgoalState:
        """The same state with every interval closed (after a pretraining rollout, whose cells are dropped)."""
        return SubgoalState(self.goal.copy(), self.k.copy(), self.r_high.copy(), np.zeros_like(self.open))
