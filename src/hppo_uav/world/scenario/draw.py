"""The generator's compiled draws and its solvability check: the packed parameters, the numba
kernels of each family (random circles, walls, corridor, crossing traffic, polygon clutter),
``GeneratorDraws`` (what every reset calls), ``sample_map``, ``rejection_stats`` and the path check
of a fixed map (``map_is_solvable``)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from hppo_uav.errors import UserError
from hppo_uav.stats import wilson_interval
from hppo_uav.world.physics import WorldState, segment_min_distance, wrap_angle
from hppo_uav.world.polygons import grid_path_exists, pack_polygons, unpack_polygons
from hppo_uav.world.scenario.spec import (
    CLUTTER_MAX_EDGES,
    FAMILIES,
    MAX_GAPS,
    WALL_SPACING,
    FixedMap,
    GeneratorSpec,
    PolygonThreat,
    Threat,
)

(G_X0LO, G_X0HI, G_Y0LO, G_Y0HI, G_XTLO, G_XTHI, G_YTLO, G_YTHI, G_NSTATIC, G_NMOVING, G_RMIN,
 G_RMAX, G_TSPEED, G_SCLEAR, G_TCLEAR, G_JITTER, G_V0, G_CELL, G_MARGIN, G_ARENA_X, G_ARENA_Y,
 G_MAXREDRAW, G_MAXDRAWS, G_NPOLY, G_PSMIN, G_PSMAX, G_SIZE) = range(27)


def pack_generator(spec: GeneratorSpec, initial_speed_mps: float) -> np.ndarray:
    g = np.zeros(G_SIZE)
    (g[G_X0LO], g[G_X0HI]), (g[G_Y0LO], g[G_Y0HI]) = spec.start_box_m
    (g[G_XTLO], g[G_XTHI]), (g[G_YTLO], g[G_YTHI]) = spec.target_box_m
    g[G_NSTATIC] = spec.n_static
    g[G_NMOVING] = spec.n_moving
    g[G_RMIN], g[G_RMAX] = spec.radius_range_m
    g[G_TSPEED] = spec.threat_speed_mps
    g[G_SCLEAR] = spec.start_clearance_m
    g[G_TCLEAR] = spec.target_clearance_m
    g[G_JITTER] = math.radians(spec.heading_jitter_deg)
    g[G_V0] = initial_speed_mps
    g[G_CELL] = spec.grid_cell_m
    g[G_MARGIN] = spec.path_margin_m
    g[G_ARENA_X] = spec.arena.length_m
    g[G_ARENA_Y] = spec.arena.width_m
    g[G_MAXREDRAW] = spec.max_threat_redraws
    g[G_MAXDRAWS] = spec.max_draws
    g[G_NPOLY] = spec.n_polygons
    g[G_PSMIN], g[G_PSMAX] = spec.polygon_size_m
    return np.concatenate([g, pack_family(spec)])


# The structured families' parameters, packed after the paper's (read only by _draw_family_one).
(G_FAMILY, G_WCOUNT_LO, G_WCOUNT_HI, G_WX_LO, G_WX_HI, G_WR_LO, G_WR_HI, G_WTILT, G_GAPS_LO, G_GAPS_HI,
 G_GAPW_LO, G_GAPW_HI, G_FARGAP, G_CW_LO, G_CW_HI, G_CL_LO, G_CL_HI, G_SLOTS, G_FULL_SIZE) = range(G_SIZE, G_SIZE + 19)


def pack_family(spec: GeneratorSpec) -> np.ndarray:
    """The structured family's part of the packed generator (all zero but the slot count for "random")."""
    g = np.zeros(G_FULL_SIZE - G_SIZE)

    def put(index: int, value) -> None:
        g[index - G_SIZE] = value

    put(G_FAMILY, FAMILIES.index(spec.family))
    put(G_WCOUNT_LO, spec.wall_count[0])
    put(G_WCOUNT_HI, spec.wall_count[1])
    put(G_WX_LO, spec.wall_x_m[0])
    put(G_WX_HI, spec.wall_x_m[1])
    put(G_WR_LO, spec.wall_radius_m[0])
    put(G_WR_HI, spec.wall_radius_m[1])
    put(G_WTILT, math.radians(spec.wall_tilt_deg))
    put(G_GAPS_LO, spec.gap_count[0])
    put(G_GAPS_HI, spec.gap_count[1])
    put(G_GAPW_LO, spec.gap_width_m[0])
    put(G_GAPW_HI, spec.gap_width_m[1])
    put(G_FARGAP, spec.far_gap_share)
    put(G_CW_LO, spec.corridor_width_m[0])
    put(G_CW_HI, spec.corridor_width_m[1])
    put(G_CL_LO, spec.corridor_length_m[0])
    put(G_CL_HI, spec.corridor_length_m[1])
    put(G_SLOTS, spec.n_threats)
    return g


@nb.njit(cache=True, nogil=True)
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@nb.njit(cache=True, nogil=True)
def path_exists(sx, sy, tx, ty, centres, radii, arena_x, arena_y, cell, margin) -> bool:
    """Can the start reach the target keeping ``margin`` from every circle? Decided on a grid.

    A cell is free when its centre keeps radius + margin from every circle (radius 0: empty slot).
    The start and the target must themselves keep radius + margin from every circle; each joins the
    grid at a free cell among its own and the eight around it whose centre it reaches in a straight
    line with the margin kept. Between cells the path is a 4-connected chain of free cells: their
    centres are one cell apart, so the polyline through them keeps at least
    margin - cell^2 / (8 (R + margin)) from every threat edge.

    The grid is never drawn: each column's blocked rows are intervals (one per circle), their
    complement is a few free runs, and runs of neighbouring columns that share a row are joined
    in a union-find. That is the same answer as a flood fill of the cells, at a fraction of the cost.
    A column blocked from edge to edge that every path must cross answers False at once.
    """
    n = radii.shape[0]
    for k in range(n):
        if radii[k] > 0.0:
            reach = radii[k] + margin
            if (math.hypot(sx - centres[k, 0], sy - centres[k, 1]) < reach
                    or math.hypot(tx - centres[k, 0], ty - centres[k, 1]) < reach):
                return False
    # Cells whose centre lies inside the arena: centre (i + 0.5) cell <= arena size.
    nx = max(1, int(math.floor(arena_x / cell + 0.5)))
    ny = max(1, int(math.floor(arena_y / cell + 0.5)))
    # Blocked row intervals per column: cells with centre strictly inside an inflated disc.
    lo = np.empty((nx, n + 1), dtype=np.int64)
    hi = np.empty((nx, n + 1), dtype=np.int64)
    count = np.zeros(nx, dtype=np.int64)
    for k in range(n):
        rad = radii[k]
        if rad <= 0.0:
            continue
        reach = rad + margin
        cx = centres[k, 0]
        cy = centres[k, 1]
        i0 = max(0, int(math.floor((cx - reach) / cell - 0.5)))
        i1 = min(nx - 1, int(math.ceil((cx + reach) / cell - 0.5)))
        for ci in range(i0, i1 + 1):
            gx = (ci + 0.5) * cell - cx
            h2 = reach * reach - gx * gx
            if h2 <= 0.0:
                continue
            h = math.sqrt(h2)
            j0 = max(0, int(math.floor((cy - h) / cell - 0.5)) + 1)
            j1 = min(ny - 1, int(math.ceil((cy + h) / cell - 0.5)) - 1)
            if j0 > j1:
                continue
            # insertion into the column's list, kept sorted by start row
            m = count[ci]
            while m > 0 and lo[ci, m - 1] > j0:
                lo[ci, m] = lo[ci, m - 1]
                hi[ci, m] = hi[ci, m - 1]
                m -= 1
            lo[ci, m] = j0
            hi[ci, m] = j1
            count[ci] += 1
    # Free runs per column (the complement of the merged blocked intervals).
    max_runs = nx * (n + 2)
    run_lo = np.empty(max_runs, dtype=np.int64)
    run_hi = np.empty(max_runs, dtype=np.int64)
    first = np.empty(nx + 1, dtype=np.int64)
    r = 0
    # A path joins a cell next to the start (columns pi - 1 .. pi + 1) to one next to the target,
    # moving one column at a time, so it crosses every column strictly between those ranges.
    start_col = min(nx - 1, max(0, int(sx / cell)))
    target_col = min(nx - 1, max(0, int(tx / cell)))
    crossed_lo = min(start_col, target_col) + 2
    crossed_hi = max(start_col, target_col) - 2
    for ci in range(nx):
        first[ci] = r
        row = 0
        for m in range(count[ci]):
            if lo[ci, m] > row:
                run_lo[r] = row
                run_hi[r] = lo[ci, m] - 1
                r += 1
            row = max(row, hi[ci, m] + 1)
        if row <= ny - 1:
            run_lo[r] = row
            run_hi[r] = ny - 1
            r += 1
        if r == first[ci] and crossed_lo <= ci <= crossed_hi:
            return False  # blocked from edge to edge, and every path crosses this column
    first[nx] = r
    parent = np.arange(r)
    for ci in range(nx - 1):
        a = first[ci]
        b = first[ci + 1]
        while a < first[ci + 1] and b < first[ci + 2]:
            if max(run_lo[a], run_lo[b]) <= min(run_hi[a], run_hi[b]):
                ra = _find(parent, a)
                rb = _find(parent, b)
                if ra != rb:
                    parent[ra] = rb
            if run_hi[a] < run_hi[b]:
                a += 1
            else:
                b += 1
    # The start and the target join the grid through the free cells among their own cell and its
    # eight neighbours whose centre they can reach in a straight line with the margin kept.
    start_roots = np.full(9, -1, dtype=np.int64)
    _entry_roots(sx, sy, centres, radii, margin, cell, nx, ny, first, run_lo, run_hi, parent, start_roots)
    target_roots = np.full(9, -2, dtype=np.int64)
    _entry_roots(tx, ty, centres, radii, margin, cell, nx, ny, first, run_lo, run_hi, parent, target_roots)
    for a in range(9):
        if start_roots[a] >= 0:
            for b in range(9):
                if start_roots[a] == target_roots[b]:
                    return True
    return False


@nb.njit(cache=True, nogil=True)
def _entry_roots(px, py, centres, radii, margin, cell, nx, ny, first, run_lo, run_hi, parent, out) -> None:
    """Union-find roots of the free cells next to point p that p reaches in a straight line."""
    pi = min(nx - 1, max(0, int(px / cell)))
    pj = min(ny - 1, max(0, int(py / cell)))
    # The nine candidate segments lie within 2 cells of p: threats beyond that cannot block them.
    near = False
    for k in range(radii.shape[0]):
        if radii[k] > 0.0 and math.hypot(px - centres[k, 0], py - centres[k, 1]) < radii[k] + margin + 2.0 * cell:
            near = True
            break
    m = 0
    for ci in range(max(0, pi - 1), min(nx, pi + 2)):
        for cj in range(max(0, pj - 1), min(ny, pj + 2)):
            run = -1
            for q in range(first[ci], first[ci + 1]):
                if run_lo[q] <= cj <= run_hi[q]:
                    run = q
            if run < 0:
                continue
            gx = (ci + 0.5) * cell
            gy = (cj + 0.5) * cell
            clear = True
            for k in range(radii.shape[0] if near else 0):
                if radii[k] > 0.0 and segment_min_distance(px - centres[k, 0], py - centres[k, 1],
                                                           gx - px, gy - py) < radii[k] + margin:
                    clear = False
                    break
            if clear:
                out[m] = _find(parent, run)
                m += 1


LAYOUT_BLOCK = 1024
"""Uniform numbers drawn from a sub-env's Generator for each new layout (more if it runs out)."""


PARALLEL_MIN_LAYOUTS = 8
"""Layouts drawn at once from which the draws run on all cores. Lower than the kernels' 64 envs:
a layout costs tens of microseconds, a step of one env about one."""


_OK, _FAILED, _RAN_OUT = 0, 1, 2


@nb.njit(cache=True, nogil=True)
def _uniform(u, cursor):
    """The next number of the block u; past its end, a placeholder (the caller then discards the
    layout and retries with a longer block)."""
    k = cursor[0]
    cursor[0] = k + 1
    return u[k] if k < u.shape[0] else 0.5


@nb.njit(cache=True, nogil=True)
def _draw_ends(u, cur, g):
    """The start, the target and the heading error of a draw, from the uniform numbers u."""
    sx = g[G_X0LO] + (g[G_X0HI] - g[G_X0LO]) * _uniform(u, cur)
    sy = g[G_Y0LO] + (g[G_Y0HI] - g[G_Y0LO]) * _uniform(u, cur)
    tx = g[G_XTLO] + (g[G_XTHI] - g[G_XTLO]) * _uniform(u, cur)
    ty = g[G_YTLO] + (g[G_YTHI] - g[G_YTLO]) * _uniform(u, cur)
    return sx, sy, tx, ty, g[G_JITTER] * (2.0 * _uniform(u, cur) - 1.0)


@nb.njit(cache=True, nogil=True)
def _place(i, g, sx, sy, tx, ty, jitter, pos, speed, heading, target) -> None:
    """Env i starts at (sx, sy) facing the target (tx, ty), give or take the jitter, at V0."""
    pos[i, 0] = sx
    pos[i, 1] = sy
    target[i, 0] = tx
    target[i, 1] = ty
    heading[i] = wrap_angle(math.atan2(ty - sy, tx - sx) + jitter)
    speed[i] = g[G_V0]


@nb.njit(cache=True, nogil=True)
def _draw_one(u, g, i, pos, speed, heading, target, threat_pos, threat_vel, threat_radius, counts) -> int:
    """Draw one solvable layout for env i from the uniform numbers u, in place.

    counts (int64, 3) receives: [1 if accepted, draws rejected by the path check, threat redraws for
    the start/target clearances]. Returns _OK, _FAILED (max_draws draws failed) or _RAN_OUT.
    """
    n_static = int(g[G_NSTATIC])
    n_threats = n_static + int(g[G_NMOVING])
    ax = g[G_ARENA_X]
    ay = g[G_ARENA_Y]
    cur = np.zeros(1, dtype=np.int64)
    n_u = u.shape[0]
    counts[:] = 0
    for _ in range(int(g[G_MAXDRAWS])):
        sx, sy, tx, ty, jitter = _draw_ends(u, cur, g)
        ok = True
        for k in range(n_threats):
            if cur[0] > n_u:
                return _RAN_OUT
            placed = False
            for _attempt in range(int(g[G_MAXREDRAW])):
                rad = g[G_RMIN] + (g[G_RMAX] - g[G_RMIN]) * _uniform(u, cur)
                cx = ax * _uniform(u, cur)
                cy = ay * _uniform(u, cur)
                if (math.hypot(cx - sx, cy - sy) - rad >= g[G_SCLEAR]
                        and math.hypot(cx - tx, cy - ty) - rad >= g[G_TCLEAR]):
                    placed = True
                    break
                counts[2] += 1
            if not placed:
                ok = False
                break
            threat_pos[i, k, 0] = cx
            threat_pos[i, k, 1] = cy
            threat_radius[i, k] = rad
            if k >= n_static:
                ang = 2.0 * math.pi * _uniform(u, cur)
                threat_vel[i, k, 0] = g[G_TSPEED] * math.cos(ang)
                threat_vel[i, k, 1] = g[G_TSPEED] * math.sin(ang)
            else:
                threat_vel[i, k, 0] = 0.0
                threat_vel[i, k, 1] = 0.0
        if cur[0] > n_u:
            return _RAN_OUT
        if ok and path_exists(sx, sy, tx, ty, threat_pos[i, :n_threats], threat_radius[i, :n_threats],
                              ax, ay, g[G_CELL], g[G_MARGIN]):
            for k in range(n_threats, threat_radius.shape[1]):
                threat_radius[i, k] = 0.0
            _place(i, g, sx, sy, tx, ty, jitter, pos, speed, heading, target)
            counts[0] = 1
            return _OK
        counts[1] += 1
    return _FAILED


@nb.njit(cache=True, parallel=True)
def _draw_batch(u, idx, g, pos, speed, heading, target, threat_pos, threat_vel, threat_radius, counts, status):
    for j in nb.prange(idx.shape[0]):
        status[j] = _draw_one(u[j], g, idx[j], pos, speed, heading, target, threat_pos, threat_vel,
                              threat_radius, counts[j])


@nb.njit(cache=True)
def _draw_batch_serial(u, idx, g, pos, speed, heading, target, threat_pos, threat_vel, threat_radius, counts,
                       status):
    for j in range(idx.shape[0]):
        status[j] = _draw_one(u[j], g, idx[j], pos, speed, heading, target, threat_pos, threat_vel,
                              threat_radius, counts[j])


# ---------------------------------------------------------------------------------------------
# Structured layout families (GeneratorSpec.family): walls, corridor, crossing traffic.

F_WALLS, F_CORRIDOR, F_CROSSING = 1, 2, 3


@nb.njit(cache=True, nogil=True)
def _between(u, cur, g, lo):
    """A uniform number in [g[lo], g[lo + 1]]."""
    return g[lo] + (g[lo + 1] - g[lo]) * _uniform(u, cur)


@nb.njit(cache=True, nogil=True)
def _count_between(u, cur, g, lo):
    """A uniform integer in [g[lo], g[lo + 1]]."""
    a = int(g[lo])
    b = int(g[lo + 1])
    return min(b, a + int((b - a + 1) * _uniform(u, cur)))


@nb.njit(cache=True, nogil=True)
def _clear_of_ends(x, y, r, g, sx, sy, tx, ty):
    return math.hypot(x - sx, y - sy) - r >= g[G_SCLEAR] and math.hypot(x - tx, y - ty) - r >= g[G_TCLEAR]


@nb.njit(cache=True, nogil=True)
def _put_circle(i, k, slots, x, y, r, vx, vy, g, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius) -> int:
    """A circle of a wall or row into slot k; returns k + 1, or -1 (the draw fails) when it would
    cover the start's or the target's clearance or no slot is left."""
    if k < 0 or k >= slots or not _clear_of_ends(x, y, r, g, sx, sy, tx, ty):
        return -1
    threat_pos[i, k, 0] = min(max(x, 0.0), g[G_ARENA_X])  # a wall's end centre lies on the border: no
    threat_pos[i, k, 1] = min(max(y, 0.0), g[G_ARENA_Y])  # rounding may put it outside
    threat_vel[i, k, 0] = vx
    threat_vel[i, k, 1] = vy
    threat_radius[i, k] = r
    return k + 1


@nb.njit(cache=True, nogil=True)
def _route_crossing(sx, sy, tx, ty, x0, dx, dy, length):
    """Where the straight start-target line crosses the wall line (x0 + dx s, dy s): its s (the
    wall's middle when the two are parallel)."""
    ex = tx - sx
    ey = ty - sy
    det = dx * ey - ex * dy
    if abs(det) < 1e-9:
        return 0.5 * length
    return (-ex * sy - ey * (x0 - sx)) / det


@nb.njit(cache=True, nogil=True)
def _draw_walls(u, cur, g, i, slots, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius, gap_c, gap_w) -> int:
    """Walls of touching circles from border to border across the route, each leaning by up to
    wall_tilt, with gap_count gaps of gap_width free width (the first, with probability far_gap_share,
    at the end of the wall far from the straight route). Returns the slots used, or -1."""
    ay = g[G_ARENA_Y]
    n_walls = _count_between(u, cur, g, G_WCOUNT_LO)
    k = 0
    for w in range(n_walls):
        xw = g[G_WX_LO] + (g[G_WX_HI] - g[G_WX_LO]) * (w + _uniform(u, cur)) / n_walls
        tilt = g[G_WTILT] * (2.0 * _uniform(u, cur) - 1.0)
        r = _between(u, cur, g, G_WR_LO)
        dx = math.sin(tilt)
        dy = math.cos(tilt)
        length = ay / dy
        x0 = xw - 0.5 * ay * math.tan(tilt)  # where the wall meets y = 0; it meets y = ay at s = length
        s_route = _route_crossing(sx, sy, tx, ty, x0, dx, dy, length)
        n_gaps = _count_between(u, cur, g, G_GAPS_LO)
        for q in range(n_gaps):
            width = min(_between(u, cur, g, G_GAPW_LO), length)
            far = _uniform(u, cur) < g[G_FARGAP]
            at = _uniform(u, cur)
            if q == 0 and far:
                gap_c[q] = 0.5 * width if s_route > 0.5 * length else length - 0.5 * width
            else:
                gap_c[q] = 0.5 * width + (length - width) * at
            gap_w[q] = width
        n_c = int(math.ceil(length / (WALL_SPACING * r))) + 1
        for j in range(n_c):
            s = length * j / (n_c - 1)
            keep = True
            for q in range(n_gaps):
                if abs(s - gap_c[q]) < 0.5 * gap_w[q] + r:
                    keep = False
            if keep:
                k = _put_circle(i, k, slots, x0 + dx * s, dy * s, r, 0.0, 0.0, g, sx, sy, tx, ty,
                                threat_pos, threat_vel, threat_radius)
                if k < 0:
                    return -1
    return k


@nb.njit(cache=True, nogil=True)
def _draw_corridor(u, cur, g, i, slots, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius) -> int:
    """A wall of touching circles across the arena at x in wall_x whose only opening leads into a
    channel of corridor_width between two rows of circles, corridor_length long behind the wall."""
    ay = g[G_ARENA_Y]
    xa = _between(u, cur, g, G_WX_LO)
    r = _between(u, cur, g, G_WR_LO)
    width = _between(u, cur, g, G_CW_LO)
    length = _between(u, cur, g, G_CL_LO)
    half = 0.5 * width + r  # from the channel's axis to a row's centres
    yc = half + r + max(0.0, ay - 2.0 * (half + r)) * _uniform(u, cur)
    k = 0
    n_c = int(math.ceil(ay / (WALL_SPACING * r))) + 1
    for j in range(n_c):
        y = ay * j / (n_c - 1)
        if abs(y - yc) >= half:
            k = _put_circle(i, k, slots, xa, y, r, 0.0, 0.0, g, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius)
    n_r = int(math.ceil(length / (WALL_SPACING * r))) + 1
    for j in range(n_r):
        x = xa + length * j / (n_r - 1)
        for side in (-1.0, 1.0):
            k = _put_circle(i, k, slots, x, yc + side * half, r, 0.0, 0.0, g, sx, sy, tx, ty,
                            threat_pos, threat_vel, threat_radius)
    return k


@nb.njit(cache=True, nogil=True)
def _draw_random_circles(u, cur, g, i, k, slots, n, moving, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius,
                         counts) -> int:
    """n circles as the paper draws them (radius, centre anywhere, redrawn until clear of the start
    and the target; a moving one in a uniform direction) into slots k, k + 1, ...; returns the next
    free slot, or -1 when one could not be placed."""
    if k < 0:
        return -1
    for _ in range(n):
        placed = False
        rad = cx = cy = 0.0
        for _attempt in range(int(g[G_MAXREDRAW])):
            rad = g[G_RMIN] + (g[G_RMAX] - g[G_RMIN]) * _uniform(u, cur)
            cx = g[G_ARENA_X] * _uniform(u, cur)
            cy = g[G_ARENA_Y] * _uniform(u, cur)
            if _clear_of_ends(cx, cy, rad, g, sx, sy, tx, ty):
                placed = True
                break
            counts[2] += 1
        if not placed or k < 0 or k >= slots:
            return -1
        vx = vy = 0.0
        if moving:
            ang = 2.0 * math.pi * _uniform(u, cur)
            vx = g[G_TSPEED] * math.cos(ang)
            vy = g[G_TSPEED] * math.sin(ang)
        k = _put_circle(i, k, slots, cx, cy, rad, vx, vy, g, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius)
    return k


@nb.njit(cache=True, nogil=True)
def _draw_crossing(u, cur, g, i, k, slots, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius, counts) -> int:
    """n_moving threats whose straight paths cross the start-target line: each picks a point at 20-80 %
    of the line, the time a UAV flying straight at V0 gets there (times 0.7-1.3), a direction within
    45 degrees of square to the line, and starts where that velocity brings it to the point at that
    time (redrawn until it starts inside the arena and clear of the start and the target)."""
    ex = tx - sx
    ey = ty - sy
    dist = math.hypot(ex, ey)
    ang = math.atan2(ey, ex)
    for _ in range(int(g[G_NMOVING])):
        placed = False
        rad = cx = cy = vx = vy = 0.0
        for _attempt in range(int(g[G_MAXREDRAW])):
            rad = g[G_RMIN] + (g[G_RMAX] - g[G_RMIN]) * _uniform(u, cur)
            f = 0.2 + 0.6 * _uniform(u, cur)
            t_cross = f * dist / g[G_V0] * (0.7 + 0.6 * _uniform(u, cur))
            side = 1.0 if _uniform(u, cur) < 0.5 else -1.0
            direction = ang + side * (0.5 * math.pi + 0.5 * math.pi * (_uniform(u, cur) - 0.5))
            vx = g[G_TSPEED] * math.cos(direction)
            vy = g[G_TSPEED] * math.sin(direction)
            cx = sx + f * ex - vx * t_cross
            cy = sy + f * ey - vy * t_cross
            if (0.0 <= cx <= g[G_ARENA_X] and 0.0 <= cy <= g[G_ARENA_Y]
                    and _clear_of_ends(cx, cy, rad, g, sx, sy, tx, ty)):
                placed = True
                break
            counts[2] += 1
        if not placed:
            return -1
        k = _put_circle(i, k, slots, cx, cy, rad, vx, vy, g, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius)
        if k < 0:
            return -1
    return k


@nb.njit(cache=True, nogil=True)
def _draw_family_one(u, g, i, pos, speed, heading, target, threat_pos, threat_vel, threat_radius, counts) -> int:
    """``_draw_one`` for a structured family: the start and the target as there, the family's
    circles, then n_static random static circles (and for walls and corridor n_moving random moving
    ones); kept when ``path_exists`` finds a path at t = 0, else the whole draw is made again."""
    family = int(g[G_FAMILY])
    slots = min(int(g[G_SLOTS]), threat_radius.shape[1])
    cur = np.zeros(1, dtype=np.int64)
    n_u = u.shape[0]
    gap_c = np.zeros(MAX_GAPS)
    gap_w = np.zeros(MAX_GAPS)
    counts[:] = 0
    for _ in range(int(g[G_MAXDRAWS])):
        sx, sy, tx, ty, jitter = _draw_ends(u, cur, g)
        if family == F_WALLS:
            k = _draw_walls(u, cur, g, i, slots, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius, gap_c, gap_w)
        elif family == F_CORRIDOR:
            k = _draw_corridor(u, cur, g, i, slots, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius)
        else:
            k = _draw_crossing(u, cur, g, i, 0, slots, sx, sy, tx, ty, threat_pos, threat_vel, threat_radius, counts)
        k = _draw_random_circles(u, cur, g, i, k, slots, int(g[G_NSTATIC]), False, sx, sy, tx, ty, threat_pos,
                                 threat_vel, threat_radius, counts)
        if family != F_CROSSING:
            k = _draw_random_circles(u, cur, g, i, k, slots, int(g[G_NMOVING]), True, sx, sy, tx, ty, threat_pos,
                                     threat_vel, threat_radius, counts)
        if cur[0] > n_u:
            return _RAN_OUT
        if k >= 0:
            for m in range(k, threat_radius.shape[1]):
                threat_radius[i, m] = 0.0
                threat_vel[i, m, 0] = 0.0
                threat_vel[i, m, 1] = 0.0
            if path_exists(sx, sy, tx, ty, threat_pos[i, :k], threat_radius[i, :k], g[G_ARENA_X], g[G_ARENA_Y],
                           g[G_CELL], g[G_MARGIN]):
                _place(i, g, sx, sy, tx, ty, jitter, pos, speed, heading, target)
                counts[0] = 1
                return _OK
        counts[1] += 1
    return _FAILED


@nb.njit(cache=True, parallel=True)
def _draw_family_batch(u, idx, g, pos, speed, heading, target, threat_pos, threat_vel, threat_radius, counts, status):
    for j in nb.prange(idx.shape[0]):
        status[j] = _draw_family_one(u[j], g, idx[j], pos, speed, heading, target, threat_pos, threat_vel,
                                     threat_radius, counts[j])


@nb.njit(cache=True)
def _draw_family_batch_serial(u, idx, g, pos, speed, heading, target, threat_pos, threat_vel, threat_radius, counts,
                              status):
    for j in range(idx.shape[0]):
        status[j] = _draw_family_one(u[j], g, idx[j], pos, speed, heading, target, threat_pos, threat_vel,
                                     threat_radius, counts[j])


@nb.njit(cache=True, nogil=True)
def _building(kind, length, depth, wing, out) -> int:
    """The local vertices of a building-like polygon (centred, longer side along x) into out (8, 2):
    0 a block, 1 an L, 2 a U (both concave), 3 a block round a courtyard (vertices 4-7: the hole,
    clockwise). Returns the shell's vertex count."""
    hx = 0.5 * length
    hy = 0.5 * depth
    t = wing * min(length, depth)
    if kind == 0 or kind == 3:
        xs = (-hx, hx, hx, -hx)
        ys = (-hy, -hy, hy, hy)
        for m in range(4):
            out[m, 0] = xs[m]
            out[m, 1] = ys[m]
        if kind == 3:
            for m in range(4):  # the courtyard, inset by the wing and run clockwise
                out[4 + m, 0] = xs[3 - m] * (1.0 - t / hx)
                out[4 + m, 1] = ys[3 - m] * (1.0 - t / hy)
        return 4
    if kind == 1:
        xs1 = (-hx, hx, hx, -hx + t, -hx + t, -hx)
        ys1 = (-hy, -hy, -hy + t, -hy + t, hy, hy)
        for m in range(6):
            out[m, 0] = xs1[m]
            out[m, 1] = ys1[m]
        return 6
    xs2 = (-hx, hx, hx, hx - t, hx - t, -hx + t, -hx + t, -hx)
    ys2 = (-hy, -hy, hy, hy, -hy + t, -hy + t, hy, hy)
    for m in range(8):
        out[m, 0] = xs2[m]
        out[m, 1] = ys2[m]
    return 8


@nb.njit(cache=True, nogil=True)
def _draw_clutter_one(u, g, i, pos, speed, heading, target, poly_edges, poly_first, poly_bound, counts) -> int:
    """``_draw_one`` for polygon clutter: start and target as there, then ``n_polygons`` buildings
    (a kind, a longer side in polygon_size_m, a depth of 0.4-1 of it, a wing of 0.3-0.45 of the
    shorter side, any rotation, anywhere; one whose enclosing circle comes within the clearance of
    the start or the target is redrawn), kept when ``polygons.grid_path_exists`` finds a path."""
    n_poly = int(g[G_NPOLY])
    ax = g[G_ARENA_X]
    ay = g[G_ARENA_Y]
    cur = np.zeros(1, dtype=np.int64)
    n_u = u.shape[0]
    local = np.zeros((CLUTTER_MAX_EDGES, 2))
    no_centres = np.zeros((0, 2))
    no_radii = np.zeros(0)
    counts[:] = 0
    edges = poly_edges[i]
    first = poly_first[i]
    bound = poly_bound[i]
    for _ in range(int(g[G_MAXDRAWS])):
        sx, sy, tx, ty, jitter = _draw_ends(u, cur, g)
        ok = True
        e = 0
        for k in range(n_poly):
            if cur[0] > n_u:
                return _RAN_OUT
            placed = False
            for _attempt in range(int(g[G_MAXREDRAW])):
                length = g[G_PSMIN] + (g[G_PSMAX] - g[G_PSMIN]) * _uniform(u, cur)
                depth = length * (0.4 + 0.6 * _uniform(u, cur))
                wing = 0.3 + 0.15 * _uniform(u, cur)
                kind = min(3, int(4.0 * _uniform(u, cur)))
                rot = 2.0 * math.pi * _uniform(u, cur)
                cx = ax * _uniform(u, cur)
                cy = ay * _uniform(u, cur)
                rad = 0.5 * math.hypot(length, depth)
                if (math.hypot(cx - sx, cy - sy) - rad >= g[G_SCLEAR]
                        and math.hypot(cx - tx, cy - ty) - rad >= g[G_TCLEAR]):
                    placed = True
                    break
                counts[2] += 1
            if not placed:
                ok = False
                break
            n_shell = _building(kind, length, depth, wing, local)
            c = math.cos(rot)
            sn = math.sin(rot)
            first[k] = e
            for ring in range(2 if kind == 3 else 1):
                v0 = 0 if ring == 0 else n_shell
                for m in range(n_shell):
                    a = v0 + m
                    b = v0 + (m + 1) % n_shell
                    edges[e, 0] = cx + c * local[a, 0] - sn * local[a, 1]
                    edges[e, 1] = cy + sn * local[a, 0] + c * local[a, 1]
                    edges[e, 2] = cx + c * local[b, 0] - sn * local[b, 1]
                    edges[e, 3] = cy + sn * local[b, 0] + c * local[b, 1]
                    e += 1
            bound[k, 0] = cx
            bound[k, 1] = cy
            bound[k, 2] = rad * (1.0 + 1e-9) + 1e-9
        if cur[0] > n_u:
            return _RAN_OUT
        if ok:
            for k in range(n_poly, bound.shape[0]):
                bound[k, 2] = 0.0
            first[n_poly:] = e
            if grid_path_exists(sx, sy, tx, ty, no_centres, no_radii, edges, first, bound, ax, ay,
                                g[G_CELL], g[G_MARGIN]):
                _place(i, g, sx, sy, tx, ty, jitter, pos, speed, heading, target)
                counts[0] = 1
                return _OK
        counts[1] += 1
    return _FAILED


@nb.njit(cache=True, parallel=True)
def _draw_clutter_batch(u, idx, g, pos, speed, heading, target, poly_edges, poly_first, poly_bound, counts, status):
    for j in nb.prange(idx.shape[0]):
        status[j] = _draw_clutter_one(u[j], g, idx[j], pos, speed, heading, target, poly_edges, poly_first,
                                      poly_bound, counts[j])


@nb.njit(cache=True)
def _draw_clutter_batch_serial(u, idx, g, pos, speed, heading, target, poly_edges, poly_first, poly_bound, counts,
                               status):
    for j in range(idx.shape[0]):
        status[j] = _draw_clutter_one(u[j], g, idx[j], pos, speed, heading, target, poly_edges, poly_first,
                                      poly_bound, counts[j])


def draw_layouts(rngs: list[np.random.Generator], idx: np.ndarray, g: np.ndarray, pos: np.ndarray,
                 speed: np.ndarray, heading: np.ndarray, target: np.ndarray, threat_pos: np.ndarray,
                 threat_vel: np.ndarray, threat_radius: np.ndarray, stats: np.ndarray, name: str,
                 polygons: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
    """Draw a fresh solvable layout into row i of the state arrays for every i in idx.

    Sub-env i takes a block of LAYOUT_BLOCK uniform numbers from its own Generator rngs[i] (and
    doubles it, from the same stream, in the rare case that the draw needs more), so its layouts
    depend on its seed alone, not on the batch, the order or the number of cores. The draws run on
    all cores. stats (int64, 3) accumulates [accepted layouts, draws rejected by the path check,
    threat redraws]. A polygon-clutter generator (n_polygons > 0) draws into ``polygons``, the
    (poly_edges, poly_first, poly_bound) arrays, and leaves the circle arrays alone.
    """
    m = idx.size
    u = np.empty((m, LAYOUT_BLOCK))
    for j, i in enumerate(idx):
        rngs[i].random(out=u[j])
    counts = np.zeros((m, 3), dtype=np.int64)
    status = np.zeros(m, dtype=np.int8)
    if g[G_NPOLY] > 0:
        assert polygons is not None
        kernel, serial = _draw_clutter_batch, _draw_clutter_batch_serial
        arrays = (pos, speed, heading, target, *polygons)
    elif g[G_FAMILY] > 0:  # a structured family (walls, corridor, crossing traffic)
        kernel, serial = _draw_family_batch, _draw_family_batch_serial
        arrays = (pos, speed, heading, target, threat_pos, threat_vel, threat_radius)
    else:
        kernel, serial = _draw_batch, _draw_batch_serial
        arrays = (pos, speed, heading, target, threat_pos, threat_vel, threat_radius)
    (kernel if m >= PARALLEL_MIN_LAYOUTS else serial)(u, idx, g, *arrays, counts, status)
    for j in np.flatnonzero(status == _RAN_OUT):
        block = u[j]
        while status[j] == _RAN_OUT:
            block = np.concatenate([block, rngs[idx[j]].random(block.size)])
            serial(block[None], idx[j:j + 1], g, *arrays, counts[j:j + 1], status[j:j + 1])
    if (status == _FAILED).any():
        raise UserError(f"scenario {name}: no solvable layout in {int(g[G_MAXDRAWS])} draws; "
                        "loosen the generator settings")
    stats += counts.sum(axis=0)


class GeneratorDraws:
    """A generator packed for the kernels: the parameter arrays of its plain generators (one, or a
    mixture's leaves) and the shares they are picked with. ``draw`` is what every reset calls; the
    shares can change between resets (``set_weights``: a curriculum) without touching the world's
    arrays, which are sized for the largest leaf."""

    def __init__(self, spec: GeneratorSpec, initial_speed_mps: float) -> None:
        leaves = spec.leaves()
        self.specs = [leaf for leaf, _ in leaves]
        self.params = [pack_generator(leaf, initial_speed_mps) for leaf in self.specs]
        self.verified = spec.verified or any(leaf.verified for leaf in self.specs)
        self.cumulative = np.ones(1)
        self.set_weights([w for _, w in leaves])

    def set_weights(self, weights) -> None:
        """The shares of the leaves (any non-negative numbers, not all 0), used from the next draw on."""
        w = np.asarray(weights, dtype=float)
        if w.shape != (len(self.specs),) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise UserError(f"generator weights must be {len(self.specs)} numbers >= 0, not all 0; got {list(weights)}")
        self.cumulative = np.cumsum(w) / w.sum()

    def draw(self, rngs: list[np.random.Generator], idx: np.ndarray, pos: np.ndarray, speed: np.ndarray,
             heading: np.ndarray, target: np.ndarray, threat_pos: np.ndarray, threat_vel: np.ndarray,
             threat_radius: np.ndarray, stats: np.ndarray,
             polygons: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
             member: np.ndarray | None = None) -> None:
        """``draw_layouts`` for every i in idx; a mixture first picks env i's leaf with one uniform
        number of rngs[i] (written to member[i] when given). A plain generator draws no extra number,
        so its layouts are those of ``draw_layouts`` itself."""
        arrays = (pos, speed, heading, target, threat_pos, threat_vel, threat_radius)
        if len(self.params) == 1:
            if member is not None:
                member[idx] = 0
            draw_layouts(rngs, idx, self.params[0], *arrays, stats, self.specs[0].name, polygons)
            return
        last = len(self.params) - 1
        pick = np.array([min(last, int(np.searchsorted(self.cumulative, rngs[i].random(), side="right")))
                         for i in idx], dtype=np.int64)
        if member is not None:
            member[idx] = pick
        for j in np.unique(pick):
            draw_layouts(rngs, idx[pick == j], self.params[j], *arrays, stats, self.specs[j].name, polygons)


class _LayoutDraws:
    """Draws layouts of one generator into the arrays of a batch of one (sample_map, rejection_stats)."""

    def __init__(self, spec: GeneratorSpec, seed: int, initial_speed_mps: float = 10.0) -> None:
        k = spec.n_threats
        self.polygons = WorldState.zeros(1, 1, 0.0, spec.n_polygons, spec.n_polygon_edges).polygons
        self.spec = spec
        self.rngs = [np.random.default_rng(seed)]
        self.draws = GeneratorDraws(spec, initial_speed_mps)
        self.pos, self.target = np.zeros((1, 2)), np.zeros((1, 2))
        self.speed, self.heading = np.zeros(1), np.zeros(1)
        self.tpos, self.tvel, self.trad = np.zeros((1, k, 2)), np.zeros((1, k, 2)), np.zeros((1, k))
        self.stats = np.zeros(3, dtype=np.int64)
        self.member = np.zeros(1, dtype=np.int64)
        self._idx = np.zeros(1, dtype=np.int64)

    def next(self) -> None:
        self.draws.draw(self.rngs, self._idx, self.pos, self.speed, self.heading, self.target,
                        self.tpos, self.tvel, self.trad, self.stats, self.polygons, self.member)


def map_polygon_arrays(m: FixedMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fixed map's polygons packed for one env (``polygons.pack_polygons``)."""
    return pack_polygons([(p.shell, p.holes) for p in m.polygon_threats])


def rejection_stats(spec: GeneratorSpec, n_scenarios: int, seed: int = 0) -> dict[str, float]:
    """Draw n_scenarios layouts and report how many whole draws the path check rejected."""
    draws = _LayoutDraws(spec, seed)
    for _ in range(n_scenarios):
        draws.next()
    accepted, rejected, redraws = (int(v) for v in draws.stats)
    return {
        "scenarios": accepted,
        "draws": accepted + rejected,
        "rejected_share": rejected / (accepted + rejected),
        "rejected_share_ci95": list(wilson_interval(rejected, accepted + rejected)),
        "threat_redraws_per_scenario": redraws / accepted,
    }


def sample_map(spec: GeneratorSpec, seed: int, initial_speed_mps: float = 10.0) -> FixedMap:
    """One generated layout frozen as a fixed map (what the env's first reset with this seed draws)."""
    d = _LayoutDraws(spec, seed, initial_speed_mps)
    d.next()
    threats = [Threat(float(d.tpos[0, j, 0]), float(d.tpos[0, j, 1]), float(d.trad[0, j]),
                      float(d.tvel[0, j, 0]), float(d.tvel[0, j, 1])) for j in range(spec.n_threats)]
    if spec.family == "random" and not spec.mix:
        static, moving = threats[: spec.n_static], threats[spec.n_static:]
    else:  # a structured family or a mixture: the slots in use, static ones by their zero velocity
        used = [t for t in threats if t.radius_m > 0.0]
        static = [t for t in used if t.vx_mps == 0.0 and t.vy_mps == 0.0]
        moving = [t for t in used if not (t.vx_mps == 0.0 and t.vy_mps == 0.0)]
    return FixedMap(
        start_xy_m=(float(d.pos[0, 0]), float(d.pos[0, 1])),
        target_xy_m=(float(d.target[0, 0]), float(d.target[0, 1])),
        heading_deg=math.degrees(float(d.heading[0])),
        speed_mps=float(d.speed[0]),
        static_threats=tuple(static),
        moving_threats=tuple(moving),
        arena=spec.arena,
        name=f"{spec.name}-seed{seed}",
        polygon_threats=tuple(PolygonThreat(shell, tuple(holes))
                              for shell, holes in unpack_polygons(*(a[0] for a in d.polygons))),
    )


def map_is_solvable(m: FixedMap, margin_m: float = GeneratorSpec.path_margin_m,
                    cell_m: float = GeneratorSpec.grid_cell_m) -> bool:
    """The generator's path check applied to a fixed map's layout at t = 0 (with polygons: the
    grid check of ``polygons.grid_path_exists``, which also counts the circles)."""
    threats = m.static_threats + m.moving_threats
    centres = np.array([[t.x_m, t.y_m] for t in threats], dtype=float).reshape(-1, 2)
    radii = np.array([t.radius_m for t in threats], dtype=float)
    if m.polygon_threats:
        return bool(grid_path_exists(m.start_xy_m[0], m.start_xy_m[1], m.target_xy_m[0], m.target_xy_m[1],
                                     centres, radii, *map_polygon_arrays(m), m.arena.length_m, m.arena.width_m,
                                     cell_m, margin_m))
    return bool(path_exists(m.start_xy_m[0], m.start_xy_m[1], m.target_xy_m[0], m.target_xy_m[1],
                            centres, radii, m.arena.length_m, m.arena.width_m, cell_m, margin_m))
