"""A planner with full knowledge: hybrid A* (Dolgov, Thrun, Montemerlo and Diebel 2008) over the
UAV's flyable motions, with time in the state for the moving threats.

It knows every threat and the future motion of the moving ones (straight lines reflected at the
arena border, as the world moves them). Split as OMPL splits a planner:

- **Motions and validity.** A node is a state (position, heading, speed, step) the world actually
  reaches. Its children are the primitives, an action (a, omega) held for ``hold_steps`` steps (and
  two loiters at V_min), each flown by the world's own step function
  ``hppo_uav.world.physics.step_one`` against the threats' positions at that step: the speed,
  turn-rate and overload limits, the swept collision test and the arena border are the
  simulator's, so a plan flies through the environment exactly as planned.
- **Heuristic: the larger of two.** (a) The obstacle-aware distance: one Dijkstra distance field
  per layout, from the arrival circle over an 8-connected grid around the static threats, a cell
  blocked only where no point of the arena in it lies outside their *union* (each of its 4 x 4
  sub-squares lies inside one circle or beyond the border), so walls of overlapping circles do not
  leak at their junctions, nor along the border past a circle that reaches over it. The circles
  are the threats themselves, not inflated by the safety margin: the world ends an episode only on
  entering R, and a ceiling must allow every path another controller may fly (coming within the
  margin is a cost, not a failure); a margin-inflated field would be a tighter heuristic but would
  call some solvable layouts unsolvable. Divided by the octile stretch and less the cells' half
  diagonals it is a lower bound in open space, and close to one along walls (the grid's detours
  are within a few cells of the true ones). (b) The turn-limited distance ignoring threats: the
  shortest curvature-bounded path to the target with free final heading (turn on the tightest
  circle, then straight), less the arrival radius.
- **Analytic expansion.** When the straight line from a popped node to the target clears every
  static threat, a pursuit shot (turn at the target, full speed) is flown by the step function up
  to arrival; if it arrives, the plan is the path to the node plus the shot.
- **Waiting shots** (the time-keyed searches). When the shot from a popped node fails (a moving
  threat on the way or on the target), the node loiters at V_min, left and right, and tries the
  shot again every ``wait_every_steps`` steps until the loiter itself ends: the plan waits and
  arrives in a window after the moving threat has gone, the part of a safe-interval search
  (Phillips and Likhachev 2011, SIPP) that the fixed time bins of the keys miss.
- **Searches** (``PlannerConfig.searches``), tried in turn until one finds a plan: a weighted A*
  (weight 1.5) whose duplicate-state key is time-free (cell, heading and speed bin: fast and
  near-optimal), then a weight-3 one that also keys on the time bin and tries waiting shots, so
  plans may loiter until a moving threat has passed. **Each is bounded by its expansion budget**
  (5,000 + 5,000 expansions).
- **A space-time tree** (``_tree``; ``PlannerConfig.tree_*``) when the searches find nothing: a
  kinodynamic RRT (LaValle and Kuffner 2001) whose nodes are world states at their own step, grown
  by pursuits of random sub-goals (some carried on until they reach it, as RRT-Connect does), and
  loiters that wait in place, each flown by the world's step; every new leg tries a shot that
  steers down the distance field to the target. The searches' keys merge states by time bins, so
  they prune the one state that waits in the right place until a gap between moving threats opens;
  the tree keeps every state it reaches and finds those gaps. Six trees of 10,000 extensions each,
  with their own seeded generator (the same state gives the same plan). Its plan is a plan like the
  searches' (``Plan.method`` says which found it); without one, its branch that survives longest
  is ``Plan.fallback``. These budgets, not the clock, bound the work, so a scenario's outcome does
  not depend on the machine's load. A wall-clock safety net (``time_limit_s``, 30 s, checked every
  256 expansions; the clock starts inside the compiled search, so compiling never counts) stops the
  work only on a machine slowed far beyond any measured, and ``Plan.clock_stopped`` says so.

Outcomes (``Plan.status``): "solved" (a plan: proof that the scenario is solvable; its length is an
upper bound on the shortest feasible path), "unsolvable" (proved: the start lies inside a threat,
the target is farther than V_max can fly in the time left, or no chain of grid cells that are not
certainly inside the static threats' union joins start and target, so no path exists even before
the moving threats are added), and "not found" (neither: the budget ran out, or the lattice is too
coarse, or only the moving threats close the way).

Without a plan, ``PlannerController`` tries its fallbacks in a copy of the env before it flies
one (the reactive controller, and the tree's longest branch followed by it): the first whose flight
arrives, else the one that survives longer, so it does at least as well as the reactive controller.

``Planner.plan`` plans from any state (mid-flight: the current threat positions and velocities and
the step count give the remaining threat motion), so it can label states for a learner; the field
of a layout is cached, so a replan costs only the search.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from hppo_uav.world import physics
from hppo_uav.world.config import WorldConfig
from hppo_uav.world.polygons import layout_first_contact, mark_cells_near

SOLVED, UNSOLVABLE, NOT_FOUND = "solved", "unsolvable", "not found"
OUTCOMES = (SOLVED, UNSOLVABLE, NOT_FOUND)


@dataclass(frozen=True)
class PlannerConfig:
    hold_steps: int = 3
    """Steps each primitive holds its action (3 s at dt = 1 s: 15-45 m)."""
    accels: tuple[float, ...] = (-1.0, 0.0, 1.0)
    """Acceleration commands of the primitives (in units of a_max)."""
    turns: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    """Turn-rate commands of the primitives (in units of omega_max; the overload limit caps them)."""
    loiter_steps: int = 13
    """Two more primitives circle at minimum speed, left and right, for this many steps (13 s is one
    full turn at V_min and omega_max): a way to wait for a moving threat to pass (0: none)."""
    cell_m: float = 10.0
    """Grid cell of the distance field."""
    heading_bins: int = 16
    speed_bins: int = 3
    time_bin_steps: int = 20
    """The time-keyed searches (see ``searches``) key states also on time bins of this many steps,
    so plans may loiter until a moving threat has passed (0: time-free there too)."""
    objective: str = "length"
    """length (shortest path, the paper's range) or time (quickest arrival)."""
    searches: tuple[tuple[float, ...], ...] = ((1.5, 5_000, False, 10.0), (3.0, 5_000, True, 20.0, 8))
    """The searches tried in turn until one finds a plan: (heuristic weight, expansion budget, keyed
    on time, cell of the duplicate-state key in m[, expansions between rounds of waiting shots,
    32 when left out]).
    The first is near-optimal (its path is within its weight of the lattice's shortest) and
    time-free (fast); the time-keyed ones also key states on the time bin and try waiting shots
    (see ``wait_every_steps``), so plans may loiter until a moving threat has passed: a moderately
    weighted one (3) that tries waiting shots often. What they leave the space-time tree takes on
    (``tree_extensions``). Their expansion budgets, not the clock, bound the search, so a scenario's
    outcome does not depend on the machine's load."""
    shot_every: int = 4
    """After a failed analytic expansion, the next is tried at least this many expansions later."""
    wait_every_steps: int = 6
    """Waiting shots (time-keyed searches only): after a failed analytic expansion, loiter at V_min
    from the node and try the shot again every this many steps, so a plan can wait until a moving
    threat has left the target or the way to it (0: none)."""
    time_limit_s: float = 30.0
    """A wall-clock safety net over all searches together (checked every 256 expansions), far above
    what the expansion budgets take: the budgets decide the outcome; a plan the clock stopped says
    so (``Plan.clock_stopped``)."""
    tree_extensions: int = 10_000
    """After the searches, a space-time tree (``_tree``: a kinodynamic RRT over sub-goal pursuits and
    loiters, every node at its own step) grows by at most this many extensions (0: none). Its plan
    is a plan like the searches' (flown by the world's step, so a proof of solvability); without
    one, its branch that survives longest is ``Plan.fallback``."""
    tree_segment_steps: int = 10
    """Steps each extension of the tree flies."""
    tree_goal_bias: float = 0.1
    """Share of the tree's sub-goals that are the target itself."""
    tree_wait_share: float = 0.2
    """Share of the tree's extensions that loiter at V_min (wait in place) instead of pursuing."""
    tree_connect_share: float = 0.25
    """Share of the tree's pursuits that go on, segment after segment, until they reach the sub-goal
    (RRT-Connect's greedy extension: long direct legs, as a learned policy flies them)."""
    tree_field_shots: bool = True
    """The tree's shots from nodes without the target in sight steer down the distance field (else
    only nodes with the target in sight shoot)."""
    tree_restarts: int = 6
    """Trees grown in turn (seeds ``tree_seed``, ``tree_seed`` + 1, ..) until one arrives: a tree's
    first branches shape all it grows later, so fresh trees find what one large tree misses."""
    tree_seed: int = 1
    """Seed of the tree's own generator: the same state and settings give the same plan."""

    def __post_init__(self) -> None:
        from hppo_uav.errors import UserError

        if self.objective not in ("length", "time"):
            raise UserError(f"planner: objective must be length or time, got {self.objective!r}")
        if min(self.hold_steps, self.heading_bins, self.speed_bins, self.shot_every) < 1:
            raise UserError("planner: hold_steps, heading_bins, speed_bins and shot_every must be >= 1")
        if not self.searches or any(len(x) not in (4, 5) or not x[0] >= 1.0 or x[1] < 1 or not x[3] > 0
                                    or (len(x) == 5 and x[4] < 1) for x in self.searches):
            raise UserError("planner: searches must be (weight >= 1, expansions >= 1, time-keyed, cell_m > 0"
                            "[, waiting-shot spacing >= 1]) tuples")
        if self.loiter_steps < 0 or self.time_bin_steps < 0:
            raise UserError("planner: loiter_steps and time_bin_steps must be >= 0")
        if not self.cell_m > 0:
            raise UserError("planner: cell_m must be > 0")
        if not self.time_limit_s > 0:
            raise UserError("planner: time_limit_s must be > 0")
        if self.tree_extensions < 0 or self.tree_segment_steps < 1 or self.tree_restarts < 0:
            raise UserError("planner: tree_extensions and tree_restarts must be >= 0, tree_segment_steps >= 1")
        if not all(0.0 <= x <= 1.0 for x in (self.tree_goal_bias, self.tree_wait_share, self.tree_connect_share)):
            raise UserError("planner: tree_goal_bias, tree_wait_share and tree_connect_share must lie in [0, 1]")


@dataclass
class Plan:
    status: str
    """"solved", "unsolvable" (proved) or "not found" (see the module docstring)."""
    actions: np.ndarray
    """(T, 2) actions in [-1, 1], one per step, that reach the target (empty unless solved)."""
    length_m: float
    time_s: float
    expansions: int
    compute_s: float
    weight: float = math.nan
    """Heuristic weight of the search that found the plan: its length is within this factor of the
    lattice's shortest."""
    reason: str = ""
    """Why a scenario is unsolvable: "start inside a threat", "out of time", "disconnected"."""
    clock_stopped: bool = False
    """The wall-clock safety net (``PlannerConfig.time_limit_s``) ended the search before its
    expansion budgets did: this outcome depends on the machine's speed."""
    method: str = ""
    """What found the plan: "search" (one of the hybrid A* searches) or "tree" (the space-time tree)."""
    fallback: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    """Not found: the tree's branch that survives longest (its actions from the start state, flown by
    the world's step without a collision), for a controller to fly before it falls back further."""

    @property
    def found(self) -> bool:
        return self.status == SOLVED


@nb.njit(cache=True)
def threat_track(threat_pos, threat_vel, threat_radius, P, steps):
    """Threat centres and velocities at each step 0..steps, moved as the world moves them."""
    k = threat_radius.shape[0]
    tp = np.zeros((steps + 1, k, 2))
    tv = np.zeros((steps + 1, k, 2))
    tp[0] = threat_pos
    tv[0] = threat_vel
    dt = P[physics.P_DT]
    ax = P[physics.P_ARENA_X]
    ay = P[physics.P_ARENA_Y]
    for t in range(steps):
        for j in range(k):
            ux = tv[t, j, 0]
            uy = tv[t, j, 1]
            x = tp[t, j, 0]
            y = tp[t, j, 1]
            if threat_radius[j] > 0.0 and (ux != 0.0 or uy != 0.0):
                x, ux = physics.fold(x + ux * dt, ux, ax)
                y, uy = physics.fold(y + uy * dt, uy, ay)
            tp[t + 1, j, 0] = x
            tp[t + 1, j, 1] = y
            tv[t + 1, j, 0] = ux
            tv[t + 1, j, 1] = uy
    return tp, tv


_OCTILE_STRETCH = 1.0824
"""An 8-connected grid path is at most this much longer than the straight path it follows."""
_SUB = 4
"""Each grid cell is covered by _SUB x _SUB sub-squares in the test 'wholly inside the union'."""


@nb.njit(cache=True)
def _blocked_cells(static_pos, static_radius, poly_edges, poly_first, poly_bound, inflate, cell, nx, ny,
                   arena_x, arena_y):
    """Cells (nx, ny) where no point of the arena lies outside the union of the open discs: every
    one of the cell's _SUB^2 sub-squares lies wholly outside the arena or wholly inside some disc
    (its centre is within the disc's radius less the sub-square's half diagonal). A sufficient
    test, so a blocked cell is certainly blocked. (The arena matters: a circle that reaches past
    the border closes the way along it.) Polygon threats block the cells that lie wholly within
    ``inflate`` m of them (the centre's signed distance below inflate less the half diagonal)."""
    blocked = np.zeros((nx, ny), np.bool_)
    half_diag = 0.5 * math.sqrt(2.0) * cell
    sub = cell / _SUB
    sub_half = 0.5 * math.sqrt(2.0) * sub
    k = static_radius.shape[0]
    for a in range(nx):  # cells wholly beyond the border
        for b in range(ny):
            if a * cell >= arena_x or b * cell >= arena_y:
                blocked[a, b] = True
    for j in range(k):
        r = static_radius[j]
        cx = static_pos[j, 0]
        cy = static_pos[j, 1]
        i0 = max(0, int((cx - r) / cell))
        i1 = min(nx - 1, int((cx + r) / cell) + 1)
        j0 = max(0, int((cy - r) / cell))
        j1 = min(ny - 1, int((cy + r) / cell) + 1)
        for a in range(i0, i1 + 1):
            for b in range(j0, j1 + 1):
                if blocked[a, b]:
                    continue
                d = math.hypot((a + 0.5) * cell - cx, (b + 0.5) * cell - cy)
                if d <= r - half_diag:
                    blocked[a, b] = True
                    continue
                if d >= r + half_diag:
                    continue
                covered = True  # the cell straddles this circle's edge: test its sub-squares
                for sa in range(_SUB):
                    for sb in range(_SUB):
                        px = a * cell + (sa + 0.5) * sub
                        py = b * cell + (sb + 0.5) * sub
                        inside = px - 0.5 * sub >= arena_x or py - 0.5 * sub >= arena_y
                        for m in range(k):
                            if inside:
                                break
                            if math.hypot(px - static_pos[m, 0], py - static_pos[m, 1]) < static_radius[m] - sub_half:
                                inside = True
                                break
                        if not inside:
                            covered = False
                            break
                    if not covered:
                        break
                blocked[a, b] = covered
    mark_cells_near(blocked, poly_edges, poly_first, poly_bound, cell, inflate - half_diag)
    return blocked


@nb.njit(cache=True)
def _distance_field(tx, ty, r_arr, static_pos, static_radius, poly_edges, poly_first, poly_bound, inflate, cell,
                    nx, ny, arena_x, arena_y):
    """Grid distance from each cell centre to the arrival circle around the static threats
    (8-connected Dijkstra over the cells not wholly inside their union; inf where none joins),
    converted to a lower bound on the path length from any point of the cell (see the module
    docstring)."""
    blocked = _blocked_cells(static_pos, static_radius, poly_edges, poly_first, poly_bound, inflate, cell, nx, ny,
                             arena_x, arena_y)
    half_diag = 0.5 * math.sqrt(2.0) * cell
    dist = np.full((nx, ny), np.inf)
    heap = [(0.0, 0, 0)]
    heap.pop()
    for a in range(nx):
        for b in range(ny):
            # cells that touch the arrival circle start at the distance of their centre from it
            qx = min(max(tx, a * cell), (a + 1) * cell)
            qy = min(max(ty, b * cell), (b + 1) * cell)
            if math.hypot(qx - tx, qy - ty) <= r_arr and not blocked[a, b]:
                dist[a, b] = max(0.0, math.hypot((a + 0.5) * cell - tx, (b + 0.5) * cell - ty) - r_arr)
                heapq.heappush(heap, (dist[a, b], a, b))
    diag = math.sqrt(2.0) * cell
    while len(heap) > 0:
        d, a, b = heapq.heappop(heap)
        if d > dist[a, b]:
            continue
        for da in range(-1, 2):
            for db in range(-1, 2):
                if da == 0 and db == 0:
                    continue
                a2 = a + da
                b2 = b + db
                if a2 < 0 or b2 < 0 or a2 >= nx or b2 >= ny or blocked[a2, b2]:
                    continue
                d2 = d + (diag if da != 0 and db != 0 else cell)
                if d2 < dist[a2, b2]:
                    dist[a2, b2] = d2
                    heapq.heappush(heap, (d2, a2, b2))
    out = np.empty((nx, ny))
    for a in range(nx):
        for b in range(ny):
            out[a, b] = max(0.0, (dist[a, b] - half_diag) / _OCTILE_STRETCH - 2.0 * half_diag)
    return out


@nb.njit(cache=True)
def _turn_distance(x, y, b, tx, ty, r_turn):
    """Shortest path with curvature <= 1 / r_turn from (x, y, heading b) to the point (tx, ty),
    final heading free: an arc on the tight circle towards the target, then the tangent; the
    straight distance when the target lies inside that circle."""
    dx = tx - x
    dy = ty - y
    c = math.cos(b)
    s = math.sin(b)
    fx = c * dx + s * dy  # target in the body frame, mirrored to the left
    fy = abs(-s * dx + c * dy)
    dc = math.hypot(fx, fy - r_turn)
    if dc <= r_turn:
        return math.hypot(fx, fy)
    beta = math.atan2(fy - r_turn, fx)
    phi = beta - math.acos(r_turn / dc) + 0.5 * math.pi
    phi = phi - 2.0 * math.pi * math.floor(phi / (2.0 * math.pi))
    return r_turn * phi + math.sqrt(dc * dc - r_turn * r_turn)


@nb.njit(cache=True)
def _now():
    with nb.objmode(t="float64"):
        t = time.perf_counter()
    return t


@nb.njit(cache=True)
def _segment_clear(x, y, tx, ty, static_pos, static_radius, row):
    """Does the straight segment to the target keep outside every static threat (the one-row
    world's polygons included)?"""
    for j in range(static_radius.shape[0]):
        d = physics.segment_min_distance(x - static_pos[j, 0], y - static_pos[j, 1], tx - x, ty - y)
        if d <= static_radius[j]:
            return False
    return layout_first_contact(0, x, y, tx - x, ty - y, row.poly_edges, row.poly_first, row.poly_bound) > 1.0


@nb.njit(cache=True)
def _pursuit_shot(s, g, tx, ty, w_max, dt, by_time, act, shot, P, rays, row, out):
    """The analytic expansion: from the one-row world's state, turn toward the target as hard as the
    limits allow (slowing while it lies more than 0.6 rad off the nose) until the flight ends
    (``event[0]``: arrival, or a collision, the border, the time). The actions go to ``shot`` from row
    ``s``; returns the rows used and the cost ``g`` grown by the flight."""
    pos, event = row.pos, out.event
    while True:
        s, g = _steer(math.atan2(ty - pos[0, 1], tx - pos[0, 0]), s, g, by_time, w_max, dt, act, shot, P, rays, row,
                      out)
        if event[0] != physics.EV_NONE:
            return s, g


@nb.njit(cache=True)
def _steer(want, s, g, by_time, w_max, dt, act, shot, P, rays, row, out):
    """One step of the one-row world turning towards the heading ``want`` as hard as the limits
    allow (slowing while it lies more than 0.6 rad off the nose), its action written to ``shot[s]``:
    returns s + 1 and the cost g grown by the step."""
    pos, heading = row.pos, row.heading
    px = pos[0, 0]
    py = pos[0, 1]
    err = physics.wrap_angle(want - heading[0])
    act[0, 0] = -1.0 if abs(err) > 0.6 else 1.0
    act[0, 1] = min(1.0, max(-1.0, err / max(w_max * dt, 1e-9)))
    shot[s, 0] = act[0, 0]
    shot[s, 1] = act[0, 1]
    physics.step_one(0, act, P, rays, row, out)
    return s + 1, g + (dt if by_time else math.hypot(pos[0, 0] - px, pos[0, 1] - py))


@nb.njit(cache=True)
def _field_shot(s, g, max_s, field, cell, tx, ty, static_pos, static_radius, w_max, dt, act, shot, P, rays, row, out):
    """The pursuit shot where the target is in sight past the static threats; where it is not, it
    steers down the distance field instead (at the lowest of 16 points three cells ahead), so a shot
    also finds its way round walls. Gives up at row ``max_s`` (``event[0]`` then no arrival)."""
    pos, heading, event = row.pos, row.heading, out.event
    nx = field.shape[0]
    ny = field.shape[1]
    look = 3.0 * cell
    while s < max_s:
        px = pos[0, 0]
        py = pos[0, 1]
        if _segment_clear(px, py, tx, ty, static_pos, static_radius, row):
            want = math.atan2(ty - py, tx - px)
        else:
            want = heading[0]
            low = np.inf
            for k in range(16):
                th = 2.0 * math.pi * k / 16.0
                a = int((px + look * math.cos(th)) / cell)
                c = int((py + look * math.sin(th)) / cell)
                if 0 <= a < nx and 0 <= c < ny and field[a, c] < low:
                    low = field[a, c]
                    want = th
        s, g = _steer(want, s, g, False, w_max, dt, act, shot, P, rays, row, out)
        if event[0] != physics.EV_NONE:
            return s, g
    return s, g


@nb.njit(cache=True)
def _setup(P, row, t0, threat_pos, threat_vel, threat_radius):
    """What a search or tree from step t0 reads first: the motion limits of the world's parameter
    vector (the episode's steps, V_min, V_max, dt, omega_max), the one-row world's target, the steps
    left, and the threats' track over them."""
    max_steps = int(P[physics.P_MAXSTEPS])
    horizon = max(0, max_steps - t0)
    tp, tv = threat_track(threat_pos, threat_vel, threat_radius, P, horizon)
    return (max_steps, P[physics.P_VMIN], P[physics.P_VMAX], P[physics.P_DT], P[physics.P_WMAX], row.target[0, 0],
            row.target[0, 1], horizon, tp, tv)


@nb.njit(cache=True)
def _nodes(cap, x0, y0, v0, b0, t0):
    """Room for ``cap`` nodes of a search or tree (x, y, speed, heading, step, cost, parent), the
    root, node 0, filled in."""
    xs, ys, vs, bs, ts, gs, parent = (np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap),
                                      np.empty(cap, np.int64), np.empty(cap), np.empty(cap, np.int64))
    xs[0], ys[0], vs[0], bs[0], ts[0], gs[0], parent[0] = x0, y0, v0, b0, t0, 0.0, -1
    return xs, ys, vs, bs, ts, gs, parent


@nb.njit(cache=True)
def _load(i, nxs, nys, nvs, nbs, nts, t0, tp, tv, row):
    """Put node i's state, and the threats as they are at its step, into the one-row world."""
    row.pos[0, 0] = nxs[i]
    row.pos[0, 1] = nys[i]
    row.speed[0] = nvs[i]
    row.heading[0] = nbs[i]
    row.steps[0] = nts[i]
    row.threat_pos[0] = tp[nts[i] - t0]
    row.threat_vel[0] = tv[nts[i] - t0]


@nb.njit(cache=True)
def _search(P, rays, row, out, x0, y0, v0, b0, t0, threat_pos, threat_vel, threat_radius,
            static_pos, static_radius, field, cell, prims, key_cell, n_head, n_speed, t_bin, by_time, weight, max_exp,
            shot_every, wait_every_steps, wait_shot_every, time_left_s):
    """Hybrid A* from (x0, y0, v0, b0) at step t0 (``field`` on cells of ``cell`` m; the state key
    on cells of ``key_cell`` m and time bins of ``t_bin`` steps, 0: time-free). Returns (found, goal node, nodes'
    parent, primitive and steps used, the analytic shot's actions, expansions, cost, seconds spent). The clock starts
    here, so compiling the function does not count against ``time_left_s``."""
    start = _now()
    deadline = start + time_left_s
    max_steps, vmin, vmax, dt, w_max, tx, ty, horizon, tp, tv = _setup(P, row, t0, threat_pos, threat_vel,
                                                                        threat_radius)
    r_arr = P[physics.P_ARRIVE]
    ay = P[physics.P_ARENA_Y]
    # The tightest turn over all speeds: the radius v / min(omega_max, n g / v) grows with v, so it is
    # V_min's; a little tighter still, as the steps' polygon can turn inside the circle.
    r_turn = 0.9 * max(vmin / max(w_max, 1e-9), vmin * vmin / P[physics.P_LATMAX])
    nx = field.shape[0]
    ny = field.shape[1]
    n_time = 1 if t_bin <= 0 else max_steps // t_bin + 1
    nky = int(math.ceil(ay / key_cell)) + 1
    best = nb.typed.Dict.empty(key_type=nb.types.int64, value_type=nb.types.float64)
    """The cheapest arrival of each state key."""
    cap = max_exp * prims.shape[0] + 1
    nxs, nys, nvs, nbs, nts, ngs, parent = _nodes(cap, x0, y0, v0, b0, t0)
    prim_of = np.empty(cap, np.int64)
    used = np.empty(cap, np.int64)  # steps of the primitive flown (fewer on the arrival step)
    goal = np.zeros(cap, np.bool_)
    shot = np.zeros((horizon + 1, 2))
    # The one-row world the motions are flown in (``Planner.plan`` made it: the target, the radii).
    pos, speed, heading, steps, tpos, tvel = row.pos, row.speed, row.heading, row.steps, row.threat_pos, row.threat_vel
    event = out.event
    act = np.zeros((1, 2))

    def h(x, y, b):
        d = max(0.0, math.hypot(tx - x, ty - y) - r_arr)
        a = min(nx - 1, max(0, int(x / cell)))
        c = min(ny - 1, max(0, int(y / cell)))
        d = max(d, field[a, c], _turn_distance(x, y, b, tx, ty, r_turn) - r_arr)
        return d / vmax if by_time else d

    def load(i):
        _load(i, nxs, nys, nvs, nbs, nts, t0, tp, tv, row)

    n = 1
    prim_of[0] = -1
    used[0] = 0
    heap = [(weight * h(x0, y0, b0), 0.0, 0)]
    expansions = 0
    next_shot = 0
    next_wait = 0
    while len(heap) > 0:
        # 1. Pop the node of least f; a goal node ends the search.
        _, _, i = heapq.heappop(heap)
        if goal[i]:
            return True, i, parent[:n], prim_of[:n], used[:n], shot[:0], expansions, ngs[i], _now() - start
        if expansions >= max_exp:
            break
        if expansions % 256 == 255 and _now() > deadline:
            break
        expansions += 1
        # 2. Analytic expansion: with the target in sight past the static threats, fly a pursuit shot.
        if expansions >= next_shot and _segment_clear(nxs[i], nys[i], tx, ty, static_pos, static_radius, row):
            load(i)
            s, g = _pursuit_shot(0, ngs[i], tx, ty, w_max, dt, by_time, act, shot, P, rays, row, out)
            if event[0] == physics.EV_ARRIVAL:
                return True, i, parent[:n], prim_of[:n], used[:n], shot[:s], expansions, g, _now() - start
            next_shot = expansions + shot_every
            # 2b. Waiting shots (time-keyed searches): the shot failed, so loiter at V_min from the
            # node, left or right, and try the shot again every ``wait_every_steps`` steps until the
            # loiter itself ends (a threat, the border, the time): it arrives in a window after a
            # moving threat has left the way or the target.
            if wait_every_steps > 0 and expansions >= next_wait:
                next_wait = expansions + wait_shot_every
                for side in (1.0, -1.0):
                    load(i)
                    g = ngs[i]
                    s = 0
                    alive = True
                    while alive:
                        for _ in range(wait_every_steps):
                            px = pos[0, 0]
                            py = pos[0, 1]
                            act[0, 0] = -1.0
                            act[0, 1] = side
                            shot[s, 0] = -1.0
                            shot[s, 1] = side
                            physics.step_one(0, act, P, rays, row, out)
                            s += 1
                            g += dt if by_time else math.hypot(pos[0, 0] - px, pos[0, 1] - py)
                            if event[0] != physics.EV_NONE:
                                alive = False
                                break
                        if event[0] == physics.EV_ARRIVAL:
                            return True, i, parent[:n], prim_of[:n], used[:n], shot[:s], expansions, g, _now() - start
                        if not alive:
                            break
                        # the loiter's state, to go on from after the shot
                        wx = pos[0, 0]
                        wy = pos[0, 1]
                        wv = speed[0]
                        wb = heading[0]
                        wt = steps[0]
                        s2, g2 = _pursuit_shot(s, g, tx, ty, w_max, dt, by_time, act, shot, P, rays, row, out)
                        if event[0] == physics.EV_ARRIVAL:
                            return True, i, parent[:n], prim_of[:n], used[:n], shot[:s2], expansions, g2, _now() - start
                        pos[0, 0] = wx
                        pos[0, 1] = wy
                        speed[0] = wv
                        heading[0] = wb
                        steps[0] = wt
                        tpos[0] = tp[wt - t0]
                        tvel[0] = tv[wt - t0]
                        event[0] = physics.EV_NONE
        # 3. Fly every primitive from the node through the world's step; keep the valid children.
        for p in range(prims.shape[0]):
            load(i)
            act[0, 0] = prims[p, 0]
            act[0, 1] = prims[p, 1]
            hold = int(prims[p, 2])
            g = ngs[i]
            ok = True
            arrived = False
            s = 0
            while s < hold:
                px = pos[0, 0]
                py = pos[0, 1]
                physics.step_one(0, act, P, rays, row, out)
                s += 1
                g += dt if by_time else math.hypot(pos[0, 0] - px, pos[0, 1] - py)
                ev = event[0]
                if ev == physics.EV_ARRIVAL:
                    arrived = True
                    break
                if ev != physics.EV_NONE:  # collision, out of bounds, or out of time
                    ok = False
                    break
            if not ok:
                continue
            x = pos[0, 0]
            y = pos[0, 1]
            # 4. Duplicate states: one per cell, heading and speed bin (and time bin).
            if not arrived:
                ih = int(math.floor((heading[0] + math.pi) / (2.0 * math.pi) * n_head)) % n_head
                iv = min(n_speed - 1, int((speed[0] - vmin) / max(vmax - vmin, 1e-9) * n_speed))
                it = 0 if t_bin <= 0 else steps[0] // t_bin
                ci = max(0, int(x / key_cell))
                cj = min(nky - 1, max(0, int(y / key_cell)))
                key = (((ci * nky + cj) * n_head + ih) * n_speed + iv) * n_time + it
                if g >= best.get(key, np.inf):
                    continue
                best[key] = g
            nxs[n] = x
            nys[n] = y
            nvs[n] = speed[0]
            nbs[n] = heading[0]
            nts[n] = steps[0]
            ngs[n] = g
            parent[n] = i
            prim_of[n] = p
            used[n] = s
            goal[n] = arrived
            # 5. Push it with f = g + weight h (a goal node with f = g).
            heapq.heappush(heap, (g + (0.0 if arrived else weight * h(x, y, heading[0])), -g, n))
            n += 1
    return False, -1, parent[:n], prim_of[:n], used[:n], shot[:0], expansions, np.inf, _now() - start


_BACK_OFF = 3
"""A tree extension that ends in a threat or beyond the border keeps its state this many steps before."""
_CONNECT = 8
"""A tree's "connect" extension flies at most this many segments towards its sub-goal."""
_LATE = 64
"""The tree grows one extension in seven from one of its latest this many nodes in time."""


@nb.njit(cache=True)
def _uniform(rng):
    """Park and Miller's minimal standard generator: the next state of ``rng[0]`` (in 1 .. 2^31 - 2)
    as a float in (0, 1). Written out, so a tree's samples depend on nothing but its seed."""
    rng[0] = rng[0] * 48271 % 2147483647
    return rng[0] / 2147483647.0


@nb.njit(cache=True)
def _tree(P, rays, row, out, x0, y0, v0, b0, t0, threat_pos, threat_vel, threat_radius, static_pos, static_radius,
          field, cell, max_ext, seg_steps, goal_bias, wait_share, connect_share, field_shots, seed, time_left_s):
    """A space-time tree (a kinodynamic RRT, LaValle and Kuffner 2001) from (x0, y0, v0, b0) at step
    t0. Each extension draws a sub-goal (the target with probability ``goal_bias``, else a uniform
    point of the arena) and a node to grow from (the nearest to the sub-goal; or, 15 % each, any node,
    or one of the latest nodes in time, so late states get their turn), and flies from there through
    the world's step: a pursuit of the sub-goal at full speed or at V_min for ``seg_steps`` steps (a
    share ``connect_share`` of them go on, a node every ``seg_steps``, until they reach it), or (with
    probability ``wait_share``) a loiter at V_min, left or right, which waits in place. A flight that
    ends in a threat, beyond the border or out of time keeps its state ``_BACK_OFF`` steps before.
    From the extension's last node a shot flies to the target (``_field_shot``: straight where it is
    in sight, down the distance field where not; only the first when ``field_shots`` is false).
    Every node carries its step, so the moving threats are where they will be: the tree keeps the
    states that wait in the right place for a gap to open, which a search keyed on time bins prunes.
    Returns (arrived, the actions to the goal, or else those of the branch that survives longest,
    their length in m, extensions, seconds spent)."""
    start = _now()
    deadline = start + time_left_s
    _, _, vmax, dt, w_max, tx, ty, horizon, tp, tv = _setup(P, row, t0, threat_pos, threat_vel,
                                                             threat_radius)
    ax = P[physics.P_ARENA_X]
    ay = P[physics.P_ARENA_Y]
    nx = field.shape[0]
    ny = field.shape[1]
    cap = 2 * max_ext + 1
    nxs, nys, nvs, nbs, nts, ngs, parent = _nodes(cap, x0, y0, v0, b0, t0)
    seg_len = np.zeros(cap, np.int64)
    acts = np.zeros((cap * seg_steps, 2))  # node n's segment: rows n * seg_steps ..
    shot = np.zeros((horizon + 1, 2))
    pos, speed, heading, steps = row.pos, row.speed, row.heading, row.steps
    event = out.event
    act = np.zeros((1, 2))
    rng = np.array([seed % 2147483646 + 1], np.int64)
    trail = np.zeros((seg_steps + 1, 5))  # the segment's states before each step: x, y, v, heading, cost
    late = np.zeros(_LATE, np.int64)
    n_late = 1
    w_late = 1

    def load(i):
        _load(i, nxs, nys, nvs, nbs, nts, t0, tp, tv, row)
        event[0] = physics.EV_NONE

    def path(i, tail, g):
        total = tail.shape[0]
        j = i
        while j > 0:
            total += seg_len[j]
            j = parent[j]
        res = np.empty((total, 2))
        end = total - tail.shape[0]
        res[end:] = tail
        j = i
        while j > 0:
            k = seg_len[j]
            res[end - k:end] = acts[j * seg_steps:j * seg_steps + k]
            end -= k
            j = parent[j]
        return res

    n = 1
    longest = 0
    ext = 0
    while ext < max_ext and n < cap:
        if ext % 256 == 255 and _now() > deadline:
            break
        ext += 1
        # 1. A sub-goal and a way of flying to it.
        if _uniform(rng) < goal_bias:
            qx = tx
            qy = ty
        else:
            qx = _uniform(rng) * ax
            qy = _uniform(rng) * ay
        u = _uniform(rng)
        mode = 2 if u < wait_share else (1 if u < wait_share + 0.25 * (1.0 - wait_share) else 0)
        side = 1.0 if _uniform(rng) < 0.5 else -1.0
        # 2. The node to grow from: the nearest to the sub-goal, or one at random, or one of the latest.
        u = _uniform(rng)
        if u < 0.15:
            i = min(n - 1, int(_uniform(rng) * n))
        elif u < 0.3:
            i = late[min(n_late - 1, int(_uniform(rng) * n_late))]
        else:
            i = 0
            d_best = np.inf
            for j in range(n):
                d = (nxs[j] - qx) ** 2 + (nys[j] - qy) ** 2
                if d < d_best:
                    d_best = d
                    i = j
        # 3. Fly the extension through the world's step: one segment, or (a "connect", a share
        # ``connect_share`` of the pursuits) segment after segment towards the sub-goal until within
        # reach of it, a node after each.
        chunks = _CONNECT if mode != 2 and _uniform(rng) < connect_share else 1
        chunks = min(chunks, cap - n)
        load(i)
        g = ngs[i]
        cur = i
        for _ in range(chunks):
            base = n * seg_steps
            s = 0
            while s < seg_steps:
                px = pos[0, 0]
                py = pos[0, 1]
                trail[s, 0] = px
                trail[s, 1] = py
                trail[s, 2] = speed[0]
                trail[s, 3] = heading[0]
                trail[s, 4] = g
                if mode == 2:
                    act[0, 0] = -1.0
                    act[0, 1] = side
                else:
                    err = physics.wrap_angle(math.atan2(qy - py, qx - px) - heading[0])
                    act[0, 0] = 1.0 if mode == 0 and abs(err) <= 0.6 else -1.0
                    act[0, 1] = min(1.0, max(-1.0, err / max(w_max * dt, 1e-9)))
                acts[base + s, 0] = act[0, 0]
                acts[base + s, 1] = act[0, 1]
                physics.step_one(0, act, P, rays, row, out)
                s += 1
                g += math.hypot(pos[0, 0] - px, pos[0, 1] - py)
                if event[0] != physics.EV_NONE:
                    break
            bad = event[0] != physics.EV_NONE and event[0] != physics.EV_ARRIVAL
            if bad:
                # The flight ends badly: keep the state a few steps before, whence another way may go on.
                s -= _BACK_OFF
                if s < 1:
                    break
                nxs[n] = trail[s, 0]
                nys[n] = trail[s, 1]
                nvs[n] = trail[s, 2]
                nbs[n] = trail[s, 3]
                nts[n] = nts[cur] + s
                ngs[n] = trail[s, 4]
            else:
                nxs[n] = pos[0, 0]
                nys[n] = pos[0, 1]
                nvs[n] = speed[0]
                nbs[n] = heading[0]
                nts[n] = steps[0]
                ngs[n] = g
            parent[n] = cur
            seg_len[n] = s
            cur = n
            n += 1
            if event[0] == physics.EV_ARRIVAL:
                return True, path(cur, shot[:0], g), g, ext, _now() - start
            if nts[cur] > nts[longest]:
                longest = cur
            # the latest nodes in time: a ring of the last _LATE nodes within two segments of the latest step
            if nts[cur] >= nts[longest] - 2 * seg_steps:
                late[w_late % _LATE] = cur
                w_late += 1
                n_late = min(w_late, _LATE)
            if bad or math.hypot(qx - pos[0, 0], qy - pos[0, 1]) < 0.5 * seg_steps * vmax * dt:
                break
        if cur == i:
            continue
        # 4. The shot to the target from the extension's last node: it flies at full speed save in
        # sharp turns, so one still on its way after 1.5 times the field's distance at V_max is given up.
        a = min(nx - 1, max(0, int(nxs[cur] / cell)))
        c = min(ny - 1, max(0, int(nys[cur] / cell)))
        if field_shots or _segment_clear(nxs[cur], nys[cur], tx, ty, static_pos, static_radius, row):
            load(cur)
            s, g2 = _field_shot(0, ngs[cur], min(horizon, int(1.5 * field[a, c] / (vmax * dt)) + 20), field, cell,
                                tx, ty, static_pos, static_radius, w_max, dt, act, shot, P, rays, row, out)
            if event[0] == physics.EV_ARRIVAL:
                return True, path(cur, shot[:s], g2), g2, ext, _now() - start
    return False, path(longest, shot[:0], ngs[longest]), np.nan, ext, _now() - start


def _no_polygons() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One env's polygon arrays with no polygon (one empty slot)."""
    return tuple(a[0] for a in physics.WorldState.zeros(1, 1).polygons)


class Planner:
    """Plans for one world configuration and arena; :meth:`plan` takes any full state."""

    def __init__(self, config: WorldConfig, arena_m: tuple[float, float], settings: PlannerConfig | None = None):
        self.config = config
        self.settings = settings or PlannerConfig()
        s = self.settings
        # The planner needs no observation: one ray that sees nothing (physics.pack_motion_params).
        self.params = physics.pack_motion_params(config, arena_m[0], arena_m[1])
        """The world's parameter vector (``physics.pack_params``) the motions are flown with."""
        self._rays = physics.Rays(np.ones(1), np.zeros(1), np.ones(1, np.bool_))
        self._obs_size = physics.MOTION_OBS_SIZE
        prims = [(a, w, s.hold_steps) for a in s.accels for w in s.turns]
        if s.loiter_steps > 0:
            prims += [(-1.0, 1.0, s.loiter_steps), (-1.0, -1.0, s.loiter_steps)]
        self._prims = np.array(prims, dtype=np.float64)
        """(a, omega, steps held) of each primitive."""
        self._nx = int(math.ceil(arena_m[0] / s.cell_m)) + 1
        self._ny = int(math.ceil(arena_m[1] / s.cell_m)) + 1
        self._field_key: bytes | None = None
        self._field: np.ndarray | None = None

    def distance_field(self, target, static_pos, static_radius, polygons=None, inflate_m: float = 0.0) -> np.ndarray:
        """The heuristic's distance field of a layout (nx, ny), cached for the last layout: a
        lower bound on the path length from each cell to the arrival circle; inf where no chain of
        cells not certainly inside the static threats joins the cell to it. ``polygons`` (one env's
        poly_edges, poly_first, poly_bound) block the cells wholly within ``inflate_m`` of them."""
        polygons = _no_polygons() if polygons is None else polygons
        key = (np.asarray(target, np.float64).tobytes() + static_pos.tobytes() + static_radius.tobytes()
               + b"".join(np.ascontiguousarray(a).tobytes() for a in polygons) + np.float64(inflate_m).tobytes())
        if key != self._field_key:
            self._field = _distance_field(float(target[0]), float(target[1]), self.config.arrival_radius_m,
                                          static_pos, static_radius, *polygons, float(inflate_m),
                                          self.settings.cell_m, self._nx, self._ny,
                                          self.params[physics.P_ARENA_X], self.params[physics.P_ARENA_Y])
            self._field_key = key
        assert self._field is not None
        return self._field

    def plan(self, pos, speed: float, heading: float, target, threat_pos, threat_vel, threat_radius,
             step: int = 0, polygons=None) -> Plan:
        """Plan from a full state: the UAV's position, speed and heading at ``step``, the target,
        and every threat's position, velocity and radius at that step (radius 0: an empty slot),
        and the static polygon threats (``polygons``: one env's poly_edges, poly_first and
        poly_bound, as a ``WorldState`` row holds them). Works from any mid-flight state (a teacher's
        query): the threats move on from there as the world moves them.

        With polygons, the distance field blocks the cells within the safety margin of them, so
        plans keep clear of walls where they can; where that closes every way, the field of the
        polygons themselves is used (and only it proves a layout unsolvable)."""
        s = self.settings
        t_start = time.perf_counter()
        threat_pos = np.ascontiguousarray(threat_pos, np.float64)
        threat_vel = np.ascontiguousarray(threat_vel, np.float64)
        threat_radius = np.ascontiguousarray(threat_radius, np.float64)
        x, y = float(pos[0]), float(pos[1])

        def done(status: str, reason: str = "", expansions: int = 0) -> Plan:
            return Plan(status=status, actions=np.zeros((0, 2)), length_m=math.nan, time_s=math.nan,
                        expansions=expansions, compute_s=time.perf_counter() - t_start, reason=reason)

        real = threat_radius > 0.0
        if np.any(real & (np.hypot(threat_pos[:, 0] - x, threat_pos[:, 1] - y) < threat_radius)):
            return done(UNSOLVABLE, "start inside a threat")
        polygons = _no_polygons() if polygons is None else tuple(np.ascontiguousarray(a) for a in polygons)
        edges, first, bound = polygons
        if layout_first_contact(0, x, y, 0.0, 0.0, edges[None], first[None], bound[None]) <= 1.0:
            return done(UNSOLVABLE, "start inside a threat")
        left_s = (self.config.max_steps - step) * self.config.dt_s
        reach = math.hypot(float(target[0]) - x, float(target[1]) - y) - self.config.arrival_radius_m
        if reach > self.config.max_speed_mps * left_s:
            return done(UNSOLVABLE, "out of time")
        static = real & ~np.any(threat_vel != 0.0, axis=1)
        static_pos = np.ascontiguousarray(threat_pos[static])
        static_radius = np.ascontiguousarray(threat_radius[static])
        a = min(self._nx - 1, max(0, int(x / s.cell_m)))
        b = min(self._ny - 1, max(0, int(y / s.cell_m)))
        field = self.distance_field(target, static_pos, static_radius, polygons,
                                    self.config.safety_margin_m if bound[:, 2].any() else 0.0)
        if not math.isfinite(field[a, b]) and bound[:, 2].any():
            field = self.distance_field(target, static_pos, static_radius, polygons, 0.0)
        if not math.isfinite(field[a, b]):
            return done(UNSOLVABLE, "disconnected")
        searched_s = 0.0
        total = 0
        found = False
        tgt = np.asarray(target, np.float64)
        for search in s.searches:
            weight, budget, time_keyed, key_cell = search[:4]
            wait_every = int(search[4]) if len(search) == 5 else 32
            t_bin = s.time_bin_steps if time_keyed else 0
            row, out = self._one_row(tgt, threat_radius, polygons)
            found, gi, parent, prim, used, shot, expansions, cost, spent_s = _search(
                self.params, self._rays, row, out, x, y, float(speed), float(heading),
                int(step), threat_pos, threat_vel, threat_radius, static_pos, static_radius, field, s.cell_m,
                self._prims, float(key_cell), s.heading_bins, s.speed_bins, t_bin, s.objective == "time",
                float(weight), int(budget), s.shot_every, s.wait_every_steps if time_keyed else 0, wait_every,
                s.time_limit_s - searched_s)
            searched_s += spent_s
            total += expansions
            if found or searched_s >= s.time_limit_s:
                break
        clock_stopped = searched_s >= s.time_limit_s
        if not found:
            longest = np.zeros((0, 2))
            for r in range(s.tree_restarts if s.tree_extensions > 0 else 0):
                if clock_stopped:
                    break
                row, out = self._one_row(tgt, threat_radius, polygons)
                arrived, acts, length, extensions, spent_s = _tree(
                    self.params, self._rays, row, out, x, y, float(speed), float(heading), int(step), threat_pos,
                    threat_vel, threat_radius, static_pos, static_radius, field, s.cell_m, s.tree_extensions,
                    s.tree_segment_steps, s.tree_goal_bias, s.tree_wait_share, s.tree_connect_share,
                    s.tree_field_shots, s.tree_seed + r,
                    s.time_limit_s - searched_s)
                searched_s += spent_s
                total += extensions
                clock_stopped = searched_s >= s.time_limit_s
                if arrived:
                    return Plan(status=SOLVED, actions=acts, length_m=float(length) if s.objective == "length"
                                else math.nan, time_s=len(acts) * self.config.dt_s, expansions=int(total),
                                compute_s=time.perf_counter() - t_start, clock_stopped=clock_stopped, method="tree")
                if len(acts) > len(longest):
                    longest = acts
            plan = done(NOT_FOUND, expansions=total)
            plan.clock_stopped = clock_stopped
            plan.fallback = longest
            return plan
        actions: list[np.ndarray] = []
        node = gi
        while parent[node] >= 0:
            actions.extend([self._prims[prim[node], :2]] * int(used[node]))
            node = parent[node]
        actions.reverse()
        acts = np.concatenate([np.array(actions, dtype=np.float64).reshape(-1, 2), shot])
        length = float(cost) if s.objective == "length" else math.nan
        return Plan(status=SOLVED, actions=acts, length_m=length, time_s=len(acts) * self.config.dt_s,
                    expansions=int(total), compute_s=time.perf_counter() - t_start, weight=float(weight),
                    clock_stopped=clock_stopped, method="search")

    def _one_row(self, target: np.ndarray, threat_radius: np.ndarray,
                 polygons: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[physics.WorldState, physics.StepOutputs]:
        """A one-env world with the layout's target, threat radii and polygons, every threat already
        avoided (the planner scores no reward), and its outputs."""
        edges, _, bound = polygons
        row = physics.WorldState.zeros(1, threat_radius.shape[0], 0.0, bound.shape[0], edges.shape[0])
        row.target[0] = target
        row.threat_radius[0] = threat_radius
        for mine, theirs in zip(row.polygons, polygons, strict=True):
            mine[0] = theirs
        row.avoided[:] = True
        row.poly_avoided[:] = True
        return row, physics.StepOutputs.zeros(1, self._obs_size)

    def plan_env(self, env, margin_m: float = 0.0) -> Plan:
        """Plan from the current state of a single environment (``ManeuverEnv``): full knowledge.
        ``margin_m`` > 0 grows every circular threat by that much first."""
        b = env.batch
        radius = b.threat_radius[0]
        if margin_m > 0:
            radius = np.where(radius > 0, radius + margin_m, 0.0)
        return self.plan(b.pos[0], b.speed[0], b.heading[0], b.target[0], b.threat_pos[0], b.threat_vel[0],
                         radius, int(b.steps[0]), tuple(a[0] for a in b.state.polygons))


class PlannerController:
    """The planner as a controller of a ``ManeuverEnv``: at the first call of each episode it plans
    from the env's full state, then replays the plan. Without a plan (unsolvable or not found) it
    knows every threat's future, so it tries its fallbacks in a copy of the env before flying one:
    the reactive controller (``controllers.greedy``) from the start, and the tree's branch that
    survives longest (``Plan.fallback``) followed by the reactive controller. It flies the first
    that arrives, else the one that survives longer (the reactive controller on a tie), so an
    episode without a plan ends at least as well as the reactive controller's would. ``plans``
    keeps each episode's plan, ``fallbacks`` what it flew without one (``FALLBACKS``; "" with a plan)
    and ``fallback_arrives`` whether that flight arrives."""

    needs_world = True
    FALLBACKS = ("reactive", "branch")

    def __init__(self, env, settings: PlannerConfig | None = None) -> None:
        from hppo_uav.controllers.greedy import GreedyAvoidController

        arena = env.scenario.arena
        self.env = env
        self.planner = Planner(env.config, (arena.length_m, arena.width_m), settings)
        self.reactive = GreedyAvoidController(env.config)
        self.plans: list[Plan] = []
        self.fallbacks: list[str] = []
        self.fallback_arrives: list[bool] = []
        self._plan: Plan | None = None
        self._script = np.zeros((0, 2))
        self._j = 0
        self._sim = None

    def reset(self) -> None:
        self._plan = None
        self._j = 0

    def _try(self, script: np.ndarray) -> tuple[bool, int]:
        """Fly ``script`` and then the reactive controller from the env's current state in a copy of
        the env (the same world, so the same flight as the real one): (arrives, steps survived; a
        flight that runs out of time survives them all)."""
        from gymnasium.vector import AutoresetMode

        from hppo_uav.envs.vector import ManeuverVectorEnv

        env = self.env.batch
        if self._sim is None:
            self._sim = ManeuverVectorEnv(1, env.scenario, env.config, autoreset_mode=AutoresetMode.DISABLED)
        sim = self._sim
        sim.set_state(*env.get_state())
        obs = sim.outputs.obs.copy()
        for j in range(self.env.config.max_steps + 1):
            action = script[j][None, :] if j < len(script) else self.reactive(obs)
            obs, _, terminated, truncated, info = sim.step(action)
            if terminated[0] or truncated[0]:
                event = int(info["event"][0])
                if event == physics.EV_ARRIVAL:
                    return True, j + 1
                return False, self.env.config.max_steps + 1 if event == physics.EV_TIMEOUT else j + 1
        return False, self.env.config.max_steps + 1

    def _choose_fallback(self, plan: Plan) -> None:
        """Without a plan: the first fallback whose flight arrives, else the one that survives longer."""
        candidates = [("reactive", np.zeros((0, 2)))]
        if len(plan.fallback):
            candidates.append(("branch", plan.fallback))
        best = None
        for name, script in candidates:
            arrives, survived = self._try(script)
            if arrives:
                best = (name, script, True, survived)
                break
            if best is None or survived > best[3]:
                best = (name, script, False, survived)
        assert best is not None
        self.fallbacks.append(best[0])
        self.fallback_arrives.append(best[2])
        self._script = best[1]

    def summary(self) -> dict:
        """What the plans so far found and cost: the count of each outcome, and per scenario its
        outcome, planning time and expansions."""
        plans = self.plans
        times = [p.compute_s for p in plans] or [math.nan]
        return {"plans_found": sum(p.found for p in plans),
                "outcomes": {o: sum(p.status == o for p in plans) for o in OUTCOMES},
                "status": [p.status for p in plans],
                "compute_s": [round(p.compute_s, 4) for p in plans],
                "expansions": [p.expansions for p in plans],
                "clock_stopped": sum(p.clock_stopped for p in plans),
                "method": [p.method for p in plans],
                "methods": {m: sum(p.method == m for p in plans) for m in ("search", "tree")},
                "fallback": self.fallbacks,
                "fallbacks": {f: sum(x == f for x in self.fallbacks) for f in self.FALLBACKS},
                "fallback_arrived": sum(self.fallback_arrives),
                "compute_ms_median": float(np.median(times) * 1e3), "compute_ms_mean": float(np.mean(times) * 1e3),
                "compute_ms_max": float(np.max(times) * 1e3)}

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self._plan is None:
            self._plan = self.planner.plan_env(self.env)
            self.plans.append(self._plan)
            if self._plan.found:
                self.fallbacks.append("")
                self.fallback_arrives.append(False)
                self._script = self._plan.actions
            else:
                self._choose_fallback(self._plan)
        j = self._j
        self._j += 1
        if j < len(self._script):
            return self._script[j][None, :]
        return self.reactive(obs)
