"""A safety shield around any controller: it vetoes an action whose short look-ahead is unsafe.

Before each step the shield flies the controller's action for ``horizon_steps`` steps held
constant, with the world's own step (``physics.step_one``), against the threats the UAV can see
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
def _first_violation(candidates, horizon, P, rays, start, row, out, first):
    """For each candidate action (C, 2): the step (1..horizon) at which its constant-action flight
    from the one-env state ``start`` first collides or leaves the arena, or horizon + 1 when it
    stays safe (arrival included). ``row`` and ``out`` are scratch (a one-env WorldState and
    StepOutputs)."""
    act = np.zeros((1, 2))
    for c in range(candidates.shape[0]):
        row.pos[:] = start.pos  # the start state, afresh for each candidate
        row.speed[:] = start.speed
        row.heading[:] = start.heading
        row.steps[:] = start.steps
        row.target[:] = start.target
        row.threat_pos[:] = start.threat_pos
        row.threat_vel[:] = start.threat_vel
        row.threat_radius[:] = start.threat_radius
        row.engaged[:] = start.engaged
        row.avoided[:] = start.avoided
        act[0, 0] = candidates[c, 0]
        act[0, 1] = candidates[c, 1]
        first[c] = horizon + 1
        for h in range(horizon):
            physics.step_one(0, act, P, rays, row, out)
            ev = out.event[0]
            if ev == physics.EV_COLLISION or ev == physics.EV_OUT_OF_BOUNDS:
                first[c] = h + 1
                break
            if ev != physics.EV_NONE:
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
        k = max(1, env.scenario.n_threats)
        self._rays = physics.Rays(np.ones(1), np.zeros(1), np.ones(1, np.bool_))
        self._start = physics.WorldState.zeros(1, k)
        self._row = physics.WorldState.zeros(1, k)
        self._out = physics.StepOutputs.zeros(1, physics.MOTION_OBS_SIZE)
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
        start = self._start
        for name in ("pos", "speed", "heading", "steps", "target", "threat_pos", "threat_vel"):
            getattr(start, name)[0] = getattr(b, name)[0]
        start.threat_radius[0] = radius
        start.avoided[0] = True  # no avoidance bookkeeping in a look-ahead
        _first_violation(cand, s.horizon_steps, self._params, self._rays, start, self._row, self._out, self._first)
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
