"""A safety shield around any controller: it vetoes an action whose short look-ahead is unsafe.

Before each step the shield flies the controller's action ahead for ``horizon_steps`` steps, with
the world's own step (``physics.step_one``), against the threats the UAV can see (edge within the
detection range, each moving on at its present velocity) and the arena border (the geofence):
held constant (the hold check), or for one step and then held on or switched to any constant
action of a grid (the recovery check, the default: some way out must remain). If no such flight
stays clear of the threats (grown by ``margin_m``) and inside the arena, the action is replaced by
the nearest safe one (Euclidean distance in the action box) among the grid, judged the same way;
when none is safe, by the one whose first violation comes latest. An arrival ends a look-ahead as
safe. The grid is flown only when the controller's action fails its first flight, so most
decisions cost one look-ahead.

What it knows is more than the rays give: the position, radius and velocity of every threat within
range (a tracker's picture), never those beyond it, and every static polygon threat (a no-fly zone,
a building) whose nearest edge lies within range, at its true edges (``margin_m`` grows circles
only). Look-aheads run in one compiled loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from hppo_uav.errors import UserError
from hppo_uav.world import physics
from hppo_uav.world.polygons import layout_signed_distance


@dataclass(frozen=True)
class ShieldConfig:
    horizon_steps: int = 16
    """Steps of the look-ahead (16 s at dt = 1 s: 240 m at V_max). Chosen with ``recover`` on 500
    validation scenarios each of the shipped paper-5 and paper-15 policies, among the hold check at
    8 and 12 steps and the recovery check at 8, 12, 16 and 24 (docs/sensing.md)."""
    margin_m: float = 0.0
    """Threats are grown by this much in the look-ahead (0: entering a threat is what is vetoed)."""
    accels: tuple[float, ...] = (-1.0, 0.0, 1.0)
    """Acceleration commands of the replacement grid."""
    turns: int = 9
    """Turn-rate commands of the replacement grid: this many, evenly over [-1, 1]."""
    recover: bool = True
    """False (the hold check): an action is safe when holding it for the whole look-ahead is. True
    (the recovery check): when, after one step of it, holding it on or switching to any action of
    the grid for the rest of the look-ahead is safe (a recovery manoeuvre exists). It vetoes a
    subset of what the hold check vetoes (a tenth to a quarter as often on the presets), and the
    grid's actions are judged the same way, at up to 28 look-aheads per candidate of a veto."""

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon_steps, int) and self.horizon_steps >= 1):
            raise UserError(f"shield: horizon_steps must be an integer >= 1 (got {self.horizon_steps!r})")
        if not self.margin_m >= 0:
            raise UserError(f"shield: margin_m must be >= 0 (got {self.margin_m!r})")
        if not (isinstance(self.turns, int) and self.turns >= 2):
            raise UserError(f"shield: turns must be an integer >= 2 (got {self.turns!r})")


@nb.njit(cache=True, inline="always")
def _copy(src, dst):
    """The moving part of a one-env state; the polygon arrays are shared by every scratch state
    (static in a look-ahead, their avoidance bookkeeping switched off)."""
    dst.pos[:] = src.pos
    dst.speed[:] = src.speed
    dst.heading[:] = src.heading
    dst.steps[:] = src.steps
    dst.target[:] = src.target
    dst.threat_pos[:] = src.threat_pos
    dst.threat_vel[:] = src.threat_vel
    dst.threat_radius[:] = src.threat_radius
    dst.engaged[:] = src.engaged
    dst.avoided[:] = src.avoided


@nb.njit(cache=True)
def _hold(a0, a1, steps, P, rays, row, out, act):
    """Fly the command (a0, a1) held for ``steps`` steps from the one-env state ``row`` (moved in
    place): the step (1..steps) of its first collision or exit, or steps + 1 when none (an arrival
    ends the flight as safe)."""
    act[0, 0] = a0
    act[0, 1] = a1
    for h in range(steps):
        physics.step_one(0, act, P, rays, row, out)
        ev = out.event[0]
        if ev == physics.EV_COLLISION or ev == physics.EV_OUT_OF_BOUNDS:
            return h + 1
        if ev != physics.EV_NONE:
            return steps + 1
    return steps + 1


@nb.njit(cache=True)
def _first_violation(candidates, lo, hi, horizon, recover, P, rays, start, row, mid, out, first):
    """For each candidate action ``candidates[lo:hi]`` (rows of (C, 2)), written to ``first[c]``:
    the step (1..horizon) at which its flight from the one-env state ``start`` first collides or
    leaves the arena, or horizon + 1 when it stays safe (arrival included).

    ``recover`` False: the candidate is held for the whole horizon. True: it is held for one step,
    then held on, or replaced by any action of ``candidates[1:]`` (the grid), for horizon - 1 steps;
    the best of these continuations counts. ``row``, ``mid`` and ``out`` are scratch."""
    act = np.zeros((1, 2))
    for c in range(lo, hi):
        _copy(start, row)
        if not recover:
            first[c] = _hold(candidates[c, 0], candidates[c, 1], horizon, P, rays, row, out, act)
            continue
        if _hold(candidates[c, 0], candidates[c, 1], 1, P, rays, row, out, act) == 1:
            first[c] = 1
            continue
        _copy(row, mid)
        best = 1 + _hold(candidates[c, 0], candidates[c, 1], horizon - 1, P, rays, row, out, act)
        r = 1
        while best <= horizon and r < candidates.shape[0]:
            if r != c:  # holding the candidate on was flown above
                _copy(mid, row)
                best = max(best, 1 + _hold(candidates[r, 0], candidates[r, 1], horizon - 1, P, rays, row, out, act))
            r += 1
        first[c] = best


@nb.njit(cache=True, inline="always")
def _load_start(state, i, start, detection_m, margin_m):
    """Copy env ``i`` of the world's ``state`` into the one-env ``start`` with only the threats within
    ``detection_m`` of the UAV (edge distance), each grown by ``margin_m``; the others emptied."""
    x = state.pos[i, 0]
    y = state.pos[i, 1]
    start.pos[0, 0] = x
    start.pos[0, 1] = y
    start.speed[0] = state.speed[i]
    start.heading[0] = state.heading[i]
    start.steps[0] = state.steps[i]
    start.target[0, 0] = state.target[i, 0]
    start.target[0, 1] = state.target[i, 1]
    for k in range(state.threat_radius.shape[1]):
        r = state.threat_radius[i, k]
        px = state.threat_pos[i, k, 0]
        py = state.threat_pos[i, k, 1]
        start.threat_pos[0, k, 0] = px
        start.threat_pos[0, k, 1] = py
        start.threat_vel[0, k, 0] = state.threat_vel[i, k, 0]
        start.threat_vel[0, k, 1] = state.threat_vel[i, k, 1]
        seen = r > 0 and math.hypot(px - x, py - y) - r < detection_m
        start.threat_radius[0, k] = r + margin_m if seen else 0.0
        start.avoided[0, k] = True  # no avoidance bookkeeping in a look-ahead
    # The polygons whose nearest edge is within range, packed into the first slots (as the world
    # fills them: an empty first slot means none), the rest emptied.
    e = 0
    q = 0
    for p in range(state.poly_bound.shape[1]):
        if state.poly_bound[i, p, 2] <= 0.0 or layout_signed_distance(
                i, p, x, y, state.poly_edges, state.poly_first, state.poly_bound, detection_m) >= detection_m:
            continue
        start.poly_first[0, q] = e
        for j in range(state.poly_first[i, p], state.poly_first[i, p + 1]):
            for c in range(4):
                start.poly_edges[0, e, c] = state.poly_edges[i, j, c]
            e += 1
        for c in range(3):
            start.poly_bound[0, q, c] = state.poly_bound[i, p, c]
        q += 1
    for p in range(q, start.poly_bound.shape[1]):
        start.poly_first[0, p] = e
        start.poly_bound[0, p, 2] = 0.0
    start.poly_first[0, start.poly_bound.shape[1]] = e


@nb.njit(cache=True)
def _decide(state, actions, executed, replaced, grid_always, detection_m, margin_m, candidates, horizon, recover,
            P, rays, start, row, mid, out, first):
    """The shield's choice for each env ``i`` of the world's ``state``, in one compiled call (a safe
    decision pays one dispatch): the controller's action ``actions[i]`` (clipped to the action box)
    when its look-ahead is safe, else the grid's action (``candidates[1:]``) whose first violation
    comes latest, the nearest to ``actions[i]`` among those (Euclidean distance in the action box;
    the first in grid order on a tie). Writes the choice to ``executed[i]`` and whether it was
    replaced to ``replaced[i]``. ``candidates[0]`` is scratch for the controller's action;
    ``first`` keeps the last env's look-aheads. ``grid_always``: fly the grid even when the action
    is safe (the same choices). Returns the number replaced."""
    n_cand = candidates.shape[0]
    n_replaced = 0
    for i in range(actions.shape[0]):
        a0 = min(max(actions[i, 0], -1.0), 1.0)  # the action box, as np.clip has it
        a1 = min(max(actions[i, 1], -1.0), 1.0)
        _load_start(state, i, start, detection_m, margin_m)
        candidates[0, 0] = a0
        candidates[0, 1] = a1
        _first_violation(candidates, 0, 1, horizon, recover, P, rays, start, row, mid, out, first)
        safe = first[0] > horizon
        if grid_always or not safe:
            _first_violation(candidates, 1, n_cand, horizon, recover, P, rays, start, row, mid, out, first)
        replaced[i] = not safe
        if safe:
            executed[i, 0] = a0
            executed[i, 1] = a1
            continue
        n_replaced += 1
        best = first[1]
        for c in range(2, n_cand):
            best = max(best, first[c])
        pick = -1
        pick_d = 0.0
        for c in range(1, n_cand):
            if first[c] == best:
                d = math.hypot(candidates[c, 0] - a0, candidates[c, 1] - a1)
                if pick < 0 or d < pick_d:
                    pick = c
                    pick_d = d
        executed[i, 0] = candidates[pick, 0]
        executed[i, 1] = candidates[pick, 1]
    return n_replaced


class BatchShield:
    """The shield's decisions for every env of a ``ManeuverVectorEnv`` at once (module doc): under
    the :class:`Shield` controller (one env: a batch of one) and under training behind the shield
    (``TrainConfig.train_shield``). ``interventions`` and ``decisions`` count the replaced and the
    judged actions since construction; ``replaced`` says which of the last call's were replaced."""

    def __init__(self, batch, settings: ShieldConfig | None = None) -> None:
        self.batch = batch
        self.settings = s = settings or ShieldConfig()
        arena = batch.scenario.arena
        self._params = physics.pack_motion_params(batch.config, arena.length_m, arena.width_m)
        self._params[physics.P_MAXSTEPS] = np.inf  # the time limit is no danger
        turns = np.linspace(-1.0, 1.0, s.turns)
        grid = [(a, w) for a in s.accels for w in turns]  # the replacements, in the order that breaks ties
        self._candidates = np.zeros((len(grid) + 1, 2))
        self._candidates[1:] = grid
        self.first = np.zeros(len(self._candidates), np.int64)
        """The last env's look-aheads: the step of each candidate's first violation (horizon + 1:
        none), the controller's action first, then the grid (flown only on a veto)."""
        self._detection_m = float(batch.config.detection_range_m)
        self._rays = physics.Rays(np.ones(1), np.zeros(1), np.ones(1, np.bool_))
        self._shape = None
        self._allocate()
        self._out = physics.StepOutputs.zeros(1, physics.MOTION_OBS_SIZE)
        self.replaced = np.zeros(batch.num_envs, np.bool_)
        self.interventions = 0
        self.decisions = 0
        self.grid_always = False
        """True: fly the whole grid at every decision, as the shield did before it checked the
        controller's action first (same choices; benchmarks/bench_shield.py times both)."""

    def _allocate(self) -> None:
        """Scratch states shaped like the env's: its threat slots and its room for polygons."""
        world = self.batch.state
        shape = (world.threat_radius.shape[1], world.poly_bound.shape[1], world.poly_edges.shape[1])
        if shape == self._shape:
            return
        self._shape = shape
        k, n_polygons, n_edges = shape
        self._start = start = physics.WorldState.zeros(1, k, 0.0, n_polygons, n_edges)
        start.poly_avoided[:] = True  # no avoidance bookkeeping in a look-ahead
        shared = {f: getattr(start, f) for f in ("poly_edges", "poly_first", "poly_bound", "poly_engaged",
                                                  "poly_avoided")}
        self._row = physics.WorldState.zeros(1, k)._replace(**shared)
        self._mid = physics.WorldState.zeros(1, k)._replace(**shared)

    def __call__(self, actions: np.ndarray) -> np.ndarray:
        """The actions flown behind the shield for ``actions`` (num_envs, 2), each clipped to the
        action box first, as a new array."""
        actions = np.asarray(actions, np.float64)
        n = len(self.replaced)
        if actions.shape != (n, 2):
            raise UserError(f"the shield judges one action per env, {n} at a time; "
                            f"got an array of shape {actions.shape}")
        s = self.settings
        self._allocate()
        executed = np.empty((n, 2))
        self.interventions += _decide(self.batch.state, actions, executed, self.replaced, self.grid_always,
                                      self._detection_m, s.margin_m, self._candidates, s.horizon_steps, s.recover,
                                      self._params, self._rays, self._start, self._row, self._mid, self._out,
                                      self.first)
        self.decisions += n
        return executed


class Shield:
    """``controller`` with its unsafe actions replaced (module doc); a controller for ``rollout.fly``.

    ``env`` is the ``ManeuverEnv`` flown (the shield reads the UAV's state and the threats within
    range from it). ``interventions`` counts the replaced actions since construction, ``decisions``
    the judged ones.
    """

    needs_world = True

    def __init__(self, controller, env, settings: ShieldConfig | None = None) -> None:
        self.controller = controller
        self.env = env
        self.judge = BatchShield(env.batch, settings)
        """The look-aheads, on the env's batch of one."""
        self.settings = self.judge.settings

    interventions = property(lambda self: self.judge.interventions,
                             lambda self, v: setattr(self.judge, "interventions", v))
    decisions = property(lambda self: self.judge.decisions, lambda self, v: setattr(self.judge, "decisions", v))
    grid_always = property(lambda self: self.judge.grid_always,
                           lambda self, v: setattr(self.judge, "grid_always", v))

    def reset(self) -> None:
        reset = getattr(self.controller, "reset", None)
        if reset is not None:
            reset()

    def current_subgoal(self):
        current = getattr(self.controller, "current_subgoal", None)
        return None if current is None else current()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action = np.asarray(self.controller(obs), np.float64)
        if action.shape[0] != 1:
            raise UserError("the shield flies one UAV: give it one observation at a time")
        return self.judge(action)
