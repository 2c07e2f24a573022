"""A planner with full knowledge: space-time A* over a lattice of motion primitives.

It knows every threat, and the future motion of the moving ones (straight lines reflected at the
arena border, as the world moves them), and searches for an action sequence that reaches the
target. Every primitive (an action (a, omega) held for ``hold_steps`` steps) is expanded by the
world's own step function, ``hppo_uav.world.physics._step_one``: the speed, turn-rate and overload
limits, the swept collision test and the arena border are the simulator's, so a returned plan flies
through the environment exactly as planned (``tests/test_planner.py`` checks this).

It answers two questions the learners cannot: (a) which scenarios any method could solve (a plan
found proves a scenario solvable, so the share of plans found is a lower bound on the ceiling of
every success rate); and (b) how short a feasible path is (the planned length is an upper bound on
the shortest feasible path: the lattice is coarse). Costs are path length (default) or flight time;
the heuristic, straight-line distance to the arrival circle (over V_max for time), is admissible.

Search state: position, heading, speed and time. States that fall into the same cell of
``cell_m`` metres, heading bin and speed bin keep only the cheapest arrival (first-arrival pruning
over a time-free key): with moving threats this can miss a plan that needed to be somewhere later,
so a scenario where no plan is found is "not found", not "unsolvable".
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from hppo_uav.world import physics
from hppo_uav.world.config import WorldConfig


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
    heading_bins: int = 16
    speed_bins: int = 3
    time_bin_steps: int = 20
    """States in the same cell, heading and speed bins but different time bins of this many steps
    are distinct, so plans may loiter until a moving threat has passed (0: time-free key)."""
    objective: str = "length"
    """length (shortest path, the paper's range) or time (quickest arrival)."""
    heuristic_weight: float = 1.2
    """1: optimal within the lattice; above 1: weighted A*, much faster, within that factor of it."""
    max_expansions: int = 30_000
    fallback_weight: float = 10.0
    """When the first search finds nothing within max_expansions, a greedier one (this weight) looks
    for any plan within fallback_expansions: a proof of solvability, with a longer path (it finds
    the long waits for a moving threat to clear the target that the first search gives up on)."""
    fallback_expansions: int = 100_000

    def __post_init__(self) -> None:
        from hppo_uav.errors import UserError

        if self.objective not in ("length", "time"):
            raise UserError(f"planner: objective must be length or time, got {self.objective!r}")
        if min(self.hold_steps, self.heading_bins, self.speed_bins, self.max_expansions, self.fallback_expansions) < 1:
            raise UserError("planner: hold_steps, heading_bins, speed_bins and the expansion budgets must be >= 1")
        if self.loiter_steps < 0 or self.time_bin_steps < 0:
            raise UserError("planner: loiter_steps and time_bin_steps must be >= 0")
        if not self.cell_m > 0 or not self.heuristic_weight >= 1.0:
            raise UserError("planner: cell_m must be > 0 and heuristic_weight >= 1")


@dataclass
class Plan:
    found: bool
    actions: np.ndarray
    """(T, 2) actions in [-1, 1], one per step, that reach the target (empty when not found)."""
    length_m: float
    time_s: float
    expansions: int
    compute_s: float
    weight: float = math.nan
    """Heuristic weight of the search that found the plan: its length is within this factor of the
    lattice's shortest."""


@nb.njit(cache=True)
def _threat_track(threat_pos, threat_vel, threat_radius, P, steps):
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
                x, ux = physics._fold(x + ux * dt, ux, ax)
                y, uy = physics._fold(y + uy * dt, uy, ay)
            tp[t + 1, j, 0] = x
            tp[t + 1, j, 1] = y
            tv[t + 1, j, 0] = ux
            tv[t + 1, j, 1] = uy
    return tp, tv


_OCTILE_STRETCH = 1.0824
"""An 8-connected grid path is at most this much longer than the straight path it follows."""


@nb.njit(cache=True)
def _distance_field(tx, ty, r_arr, threat_pos, threat_vel, threat_radius, cell, nx, ny):
    """Shortest 8-connected grid distance from each cell centre to the arrival circle, around the
    static threats (a cell counts as blocked only when it lies wholly inside one). Divided by the
    octile stretch and less half a cell diagonal, it is a lower bound on the path length from any
    point of the cell: the A* heuristic."""
    blocked = np.zeros((nx, ny), np.bool_)
    half_diag = 0.5 * math.sqrt(2.0) * cell
    for j in range(threat_radius.shape[0]):
        r = threat_radius[j]
        if r <= half_diag or threat_vel[j, 0] != 0.0 or threat_vel[j, 1] != 0.0:
            continue
        cx = threat_pos[j, 0]
        cy = threat_pos[j, 1]
        i0 = max(0, int((cx - r) / cell))
        i1 = min(nx - 1, int((cx + r) / cell) + 1)
        j0 = max(0, int((cy - r) / cell))
        j1 = min(ny - 1, int((cy + r) / cell) + 1)
        for a in range(i0, i1 + 1):
            for b in range(j0, j1 + 1):
                if math.hypot((a + 0.5) * cell - cx, (b + 0.5) * cell - cy) < r - half_diag:
                    blocked[a, b] = True
    dist = np.full((nx, ny), np.inf)
    heap = [(0.0, 0, 0)]
    heap.pop()
    for a in range(nx):
        for b in range(ny):
            d = math.hypot((a + 0.5) * cell - tx, (b + 0.5) * cell - ty) - r_arr
            if d <= half_diag and not blocked[a, b]:
                dist[a, b] = max(0.0, d)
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
    return dist / _OCTILE_STRETCH - half_diag


@nb.njit(cache=True)
def _search(P, ray_cos, ray_sin, front, x0, y0, v0, b0, t0, target, threat_pos, threat_vel, threat_radius,
            prims, cell, n_head, n_speed, t_bin, by_time, weight, max_exp):
    """A* from (x0, y0, v0, b0) at step t0. Returns (found, goal node, nodes' parent, primitive and
    steps used, expansions, cost)."""
    max_steps = int(P[physics.P_MAXSTEPS])
    vmax = P[physics.P_VMAX]
    vmin = P[physics.P_VMIN]
    r_arr = P[physics.P_ARRIVE]
    ax = P[physics.P_ARENA_X]
    ay = P[physics.P_ARENA_Y]
    tx = target[0]
    ty = target[1]
    tp, tv = _threat_track(threat_pos, threat_vel, threat_radius, P, max_steps - t0)
    k = threat_radius.shape[0]
    nx = int(math.ceil(ax / cell)) + 1
    ny = int(math.ceil(ay / cell)) + 1
    n_time = 1 if t_bin <= 0 else max_steps // t_bin + 1
    best = np.full(nx * ny * n_head * n_speed * n_time, np.inf, np.float32)
    cap = max_exp * prims.shape[0] + 1
    nxs = np.empty(cap)
    nys = np.empty(cap)
    nvs = np.empty(cap)
    nbs = np.empty(cap)
    nts = np.empty(cap, np.int64)
    ngs = np.empty(cap)
    parent = np.empty(cap, np.int64)
    prim_of = np.empty(cap, np.int64)
    used = np.empty(cap, np.int64)  # steps of the primitive flown (fewer on the arrival step)
    goal = np.zeros(cap, np.bool_)
    # One-row world arrays for the step function.
    pos = np.zeros((1, 2))
    speed = np.zeros(1)
    heading = np.zeros(1)
    steps = np.zeros(1, np.int64)
    tgt = np.zeros((1, 2))
    tgt[0, 0] = tx
    tgt[0, 1] = ty
    tpos = np.zeros((1, k, 2))
    tvel = np.zeros((1, k, 2))
    trad = np.zeros((1, k))
    trad[0] = threat_radius
    engaged = np.zeros((1, k), np.bool_)
    avoided = np.ones((1, k), np.bool_)
    obs = np.zeros((1, 5 + ray_cos.shape[0] * 3 + 4), np.float32)
    reward = np.zeros(1, np.float32)
    terms = np.zeros((1, 5), np.float32)
    cost = np.zeros(1, np.float32)
    term = np.zeros(1, np.bool_)
    trunc = np.zeros(1, np.bool_)
    event = np.zeros(1, np.int8)
    clear = np.zeros(1)
    act = np.zeros((1, 2))

    field = _distance_field(tx, ty, r_arr, threat_pos, threat_vel, threat_radius, cell, nx, ny)

    def h(x, y):
        d = max(0.0, math.hypot(tx - x, ty - y) - r_arr)
        a = min(nx - 1, max(0, int(x / cell)))
        b = min(ny - 1, max(0, int(y / cell)))
        d = max(d, field[a, b])
        return d / vmax if by_time else d

    n = 1
    nxs[0] = x0
    nys[0] = y0
    nvs[0] = v0
    nbs[0] = b0
    nts[0] = t0
    ngs[0] = 0.0
    parent[0] = -1
    prim_of[0] = -1
    used[0] = 0
    heap = [(weight * h(x0, y0), 0.0, 0)]
    expansions = 0
    while len(heap) > 0:
        _, _, i = heapq.heappop(heap)
        if goal[i]:
            return True, i, parent[:n], prim_of[:n], used[:n], expansions, ngs[i]
        if expansions >= max_exp:
            break
        expansions += 1
        for p in range(prims.shape[0]):
            pos[0, 0] = nxs[i]
            pos[0, 1] = nys[i]
            speed[0] = nvs[i]
            heading[0] = nbs[i]
            steps[0] = nts[i]
            t = nts[i] - t0
            tpos[0] = tp[t]
            tvel[0] = tv[t]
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
                physics._step_one(0, act, P, ray_cos, ray_sin, front, pos, speed, heading, steps, tgt, tpos, tvel,
                                  trad, engaged, avoided, obs, reward, terms, cost, term, trunc, event, clear)
                s += 1
                g += P[physics.P_DT] if by_time else math.hypot(pos[0, 0] - px, pos[0, 1] - py)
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
            if not arrived:
                ih = int(math.floor((heading[0] + math.pi) / (2.0 * math.pi) * n_head)) % n_head
                iv = min(n_speed - 1, int((speed[0] - vmin) / max(vmax - vmin, 1e-9) * n_speed))
                it = 0 if t_bin <= 0 else steps[0] // t_bin
                key = (((int(x / cell) * ny + int(y / cell)) * n_head + ih) * n_speed + iv) * n_time + it
                if g >= best[key]:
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
            heapq.heappush(heap, (g + (0.0 if arrived else weight * h(x, y)), -g, n))
            n += 1
    return False, -1, parent[:n], prim_of[:n], used[:n], expansions, np.inf


class Planner:
    """Plans for one world configuration; :meth:`plan` takes a scenario's full state."""

    def __init__(self, config: WorldConfig, arena_m: tuple[float, float], settings: PlannerConfig | None = None):
        self.config = config
        self.settings = settings or PlannerConfig()
        s = self.settings
        p = physics.pack_params(config, arena_m[0], arena_m[1])
        # The planner needs no observation: a detection range of zero makes the step function skip
        # the ray casts (it never affects motion, collision or arrival).
        p[physics.P_RANGE] = 1e-9
        self._params = p
        self._ray_cos = np.ones(1)
        self._ray_sin = np.zeros(1)
        self._front = np.ones(1, np.bool_)
        prims = [(a, w, s.hold_steps) for a in s.accels for w in s.turns]
        if s.loiter_steps > 0:
            prims += [(-1.0, 1.0, s.loiter_steps), (-1.0, -1.0, s.loiter_steps)]
        self._prims = np.array(prims, dtype=np.float64)
        """(a, omega, steps held) of each primitive."""

    def plan(self, pos, speed: float, heading: float, target, threat_pos, threat_vel, threat_radius,
             step: int = 0) -> Plan:
        s = self.settings
        t0 = time.perf_counter()
        total = 0
        for weight, budget in ((s.heuristic_weight, s.max_expansions), (s.fallback_weight, s.fallback_expansions)):
            found, gi, parent, prim, used, expansions, cost = _search(
                self._params, self._ray_cos, self._ray_sin, self._front, float(pos[0]), float(pos[1]),
                float(speed), float(heading), int(step), np.asarray(target, np.float64),
                np.ascontiguousarray(threat_pos, np.float64), np.ascontiguousarray(threat_vel, np.float64),
                np.ascontiguousarray(threat_radius, np.float64), self._prims, s.cell_m,
                s.heading_bins, s.speed_bins, s.time_bin_steps, s.objective == "time", weight, budget)
            total += expansions
            if found or s.fallback_weight <= s.heuristic_weight:
                break
        actions: list[np.ndarray] = []
        if found:
            node = gi
            while parent[node] >= 0:
                actions.extend([self._prims[prim[node], :2]] * int(used[node]))
                node = parent[node]
            actions.reverse()
        acts = np.array(actions, dtype=np.float64).reshape(-1, 2)
        dt = self.config.dt_s
        length = float(cost) if found and s.objective == "length" else math.nan
        return Plan(found=bool(found), actions=acts, length_m=length, time_s=len(acts) * dt if found else math.nan,
                    expansions=int(total), compute_s=time.perf_counter() - t0,
                    weight=float(weight) if found else math.nan)

    def plan_env(self, env) -> Plan:
        """Plan from the current state of a single environment (``ManeuverEnv``): full knowledge."""
        b = env.batch
        return self.plan(b.pos[0], b.speed[0], b.heading[0], b.target[0], b.threat_pos[0], b.threat_vel[0],
                         b.threat_radius[0], int(b.steps[0]))


class PlannerController:
    """The planner as a controller of a ``ManeuverEnv``: at the first call of each episode it plans
    from the env's full state, then replays the plan. Without a plan it flies straight on (and so
    fails); ``plans`` keeps each episode's plan."""

    needs_world = True

    def __init__(self, env, settings: PlannerConfig | None = None) -> None:
        arena = env.scenario.arena
        self.env = env
        self.planner = Planner(env.config, (arena.length_m, arena.width_m), settings)
        self.plans: list[Plan] = []
        self._plan: Plan | None = None
        self._j = 0

    def reset(self) -> None:
        self._plan = None
        self._j = 0

    def summary(self) -> dict:
        """What the plans so far found and cost: counts, and per scenario whether the first
        (near-optimal) search found it, its planning time and expansions."""
        plans, first = self.plans, self.planner.settings.heuristic_weight
        times = [p.compute_s for p in plans] or [math.nan]
        return {"plans_found": sum(p.found for p in plans),
                "found_by_fallback": sum(p.found and p.weight != first for p in plans),
                "first_search": [p.found and p.weight == first for p in plans],
                "compute_s": [round(p.compute_s, 4) for p in plans],
                "expansions": [p.expansions for p in plans],
                "compute_ms_median": float(np.median(times) * 1e3), "compute_ms_mean": float(np.mean(times) * 1e3),
                "compute_ms_max": float(np.max(times) * 1e3)}

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self._plan is None:
            self._plan = self.planner.plan_env(self.env)
            self.plans.append(self._plan)
        plan = self._plan
        if self._j < len(plan.actions):
            action = plan.actions[self._j]
        else:
            action = np.zeros(2)
        self._j += 1
        return action[None, :]
