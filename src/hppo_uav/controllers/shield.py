"""A safety shield around any controller: it vetoes an action whose short look-ahead is unsafe.

Before each step the shield flies the controller's action for ``horizon_steps`` steps held
constant, with the world's own step (``physics._step_one``), against the threats the UAV can see
(edge within the detection range, each moving on at its present velocity) and the arena border
(the geofence). If that flight enters a threat (grown by ``margin_m``) or leaves the arena, the
action is replaced by the nearest safe one (Euclidean distance in the action box) among a grid of
constant actions; when none is safe, by the one whose first violation comes latest. An arrival
ends a look-ahead as safe.

What it knows is more than the rays give: the position, radius and velocity of every threat within
range (a tracker's picture), never those beyond it. Look-aheads run in one compiled loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from hppo_uav.errors import UserError
from hppo_uav.world import physics


@dataclass(frozen=True)
class ShieldConfig:
    horizon_steps: int = 8
    """Steps of the constant-action look-ahead (8 s at dt = 1 s: 120 m at V_max). Chosen among 5, 8
    and 12 on 500 validation scenarios of the shipped paper-5 policy (docs/sensing.md)."""
    margin_m: float = 0.0
    """Threats are grown by this much in the look-ahead (0: entering a threat is what is vetoed)."""
    accels: tuple[float, ...] = (-1.0, 0.0, 1.0)
    """Acceleration commands of the replacement grid."""
    turns: int = 9
    """Turn-rate commands of the replacement grid: this many, evenly over [-1, 1]."""

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon_steps, int) and self.horizon_steps >= 1):
            raise UserError(f"shield: horizon_steps must be an integer >= 1 (got {self.horizon_steps!r})")
        if not self.margin_m >= 0:
            raise UserError(f"shield: margin_m must be >= 0 (got {self.margin_m!r})")
        if not (isinstance(self.turns, int) and self.turns >= 2):
            raise UserError(f"shield: turns must be an integer >= 2 (got {self.turns!r})")


@nb.njit(cache=True)
def _first_violation(candidates, horizon, P, pos0, speed0, heading0, steps0, target0, tpos0, tvel0, trad0, out):
    """For each candidate action (C, 2): the step (1..horizon) at which its constant-action flight
    first collides or leaves the arena, or horizon + 1 when it stays safe (arrival included)."""
    k = trad0.shape[0]
    pos = np.zeros((1, 2))
    speed = np.zeros(1)
    heading = np.zeros(1)
    steps = np.zeros(1, np.int64)
    tgt = np.zeros((1, 2))
    tpos = np.zeros((1, k, 2))
    tvel = np.zeros((1, k, 2))
    trad = np.zeros((1, k))
    engaged = np.zeros((1, k), np.bool_)
    avoided = np.ones((1, k), np.bool_)
    obs = np.zeros((1, physics.MOTION_OBS_SIZE), np.float32)
    reward = np.zeros(1, np.float32)
    terms = np.zeros((1, 5), np.float32)
    cost = np.zeros(1, np.float32)
    term = np.zeros(1, np.bool_)
    trunc = np.zeros(1, np.bool_)
    event = np.zeros(1, np.int8)
    clear = np.zeros(1)
    act = np.zeros((1, 2))
    ray_cos = np.ones(1)
    ray_sin = np.zeros(1)
    front = np.ones(1, np.bool_)
    for c in range(candidates.shape[0]):
        pos[0, 0] = pos0[0]
        pos[0, 1] = pos0[1]
        speed[0] = speed0
        heading[0] = heading0
        steps[0] = steps0
        tgt[0, 0] = target0[0]
        tgt[0, 1] = target0[1]
        tpos[0] = tpos0
        tvel[0] = tvel0
        trad[0] = trad0
        act[0, 0] = candidates[c, 0]
        act[0, 1] = candidates[c, 1]
        out[c] = horizon + 1
        for h in range(horizon):
            physics._step_one(0, act, P, ray_cos, ray_sin, front, pos, speed, heading, steps, tgt, tpos, tvel,
                              trad, engaged, avoided, obs, reward, terms, cost, term, trunc, event, clear)
            if event[0] == physics.EV_COLLISION or event[0] == physics.EV_OUT_OF_BOUNDS:
                out[c] = h + 1
                break
            if event[0] != physics.EV_NONE:
                break


class Shield:
    """``controller`` with its unsafe actions replaced (module doc); a controller for ``rollout.fly``.

    ``env`` is the ``ManeuverEnv`` flown (the shield reads the UAV's state and the threats within
    range from it). ``interventions`` counts the replaced actions since construction.
    """

    needs_world = True

    def __init__(self, controller, env, settings: ShieldConfig | None = None) -> None:
        self.controller = controller
        self.env = env
        self.settings = s = settings or ShieldConfig()
        arena = env.scenario.arena
        self._params = physics.pack_motion_params(env.config, arena.length_m, arena.width_m)
        self._params[physics.P_MAXSTEPS] = np.inf  # the time limit is no danger
        turns = np.linspace(-1.0, 1.0, s.turns)
        self._grid = np.array([(a, w) for a in s.accels for w in turns], np.float64)
        self._candidates = np.zeros((len(self._grid) + 1, 2))
        self._candidates[1:] = self._grid
        self._first = np.zeros(len(self._candidates), np.int64)
        self.interventions = 0
        self.decisions = 0

    def reset(self) -> None:
        reset = getattr(self.controller, "reset", None)
        if reset is not None:
            reset()

    def current_subgoal(self):
        current = getattr(self.controller, "current_subgoal", None)
        return None if current is None else current()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action = np.clip(np.asarray(self.controller(obs), np.float64), -1.0, 1.0)
        if action.shape[0] != 1:
            raise UserError("the shield flies one UAV: give it one observation at a time")
        b = self.env.batch
        s = self.settings
        x, y = b.pos[0]
        edge = np.hypot(b.threat_pos[0, :, 0] - x, b.threat_pos[0, :, 1] - y) - b.threat_radius[0]
        seen = (b.threat_radius[0] > 0) & (edge < self.env.config.detection_range_m)
        radius = np.where(seen, b.threat_radius[0] + s.margin_m, 0.0)
        cand = self._candidates
        cand[0] = action[0]
        _first_violation(cand, s.horizon_steps, self._params, b.pos[0], float(b.speed[0]), float(b.heading[0]),
                         int(b.steps[0]), b.target[0], b.threat_pos[0], b.threat_vel[0], radius, self._first)
        self.decisions += 1
        if self._first[0] > s.horizon_steps:
            return action
        self.interventions += 1
        first = self._first[1:]
        dist = np.hypot(self._grid[:, 0] - action[0, 0], self._grid[:, 1] - action[0, 1])
        best = first.max()
        pick = np.flatnonzero(first == best)
        j = pick[np.argmin(dist[pick])]
        return self._grid[j][None, :].copy()
