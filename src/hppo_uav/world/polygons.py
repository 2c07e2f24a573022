"""Polygon threats: compiled geometry on edge lists, and the packing of polygons into arrays.

A layout's polygons (concave ones and ones with holes included) are held as three arrays per env:

    poly_edges (E, 4) m: each edge's end points x0, y0, x1, y1 (every ring closed, holes included);
    poly_first (P + 1,) int: polygon p owns edges poly_first[p] .. poly_first[p + 1] - 1;
    poly_bound (P, 3) m: the smallest-enclosing-ish circle cx, cy, r of each polygon (r = 0: empty slot),
        used only to skip polygons that cannot matter (a ray, a step or a distance that stays
        farther than r from c cannot meet the polygon), never to decide anything.

Geometry is exact (on float64): a step or a ray meets a polygon at the first parameter where the
segment crosses one of its edges, or at 0 when it starts inside (even-odd rule over all rings, so
holes are outside). A 15 m step cannot tunnel through a 1 m wall: each edge is tested, not sampled.
Touching an edge or a vertex counts as contact (the circles' tangent rule would differ only on a set
of measure zero). The batched world calls the per-env functions below from ``physics``; they are
kept apart from the circle code so that the two merge and read separately.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_NO_HIT = 2.0  # as physics._NO_HIT: "no contact within this segment" for s in [0, 1]
_jit = nb.njit(cache=True, fastmath=False, nogil=True)


# ---------------------------------------------------------------------------------------------
# Primitives on one edge list (the functions the oracle tests check against shapely).


@_jit
def point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from point p to the segment a-b."""
    ex = bx - ax
    ey = by - ay
    wx = px - ax
    wy = py - ay
    ee = ex * ex + ey * ey
    s = 0.0
    if ee > 0.0:
        s = min(1.0, max(0.0, (wx * ex + wy * ey) / ee))
    qx = wx - s * ex
    qy = wy - s * ey
    return math.sqrt(qx * qx + qy * qy)


@_jit
def segment_edge_crossing(px: float, py: float, dx: float, dy: float,
                          ax: float, ay: float, bx: float, by: float) -> float:
    """The s in [0, 1] where p + s d meets the segment a-b (2 when it does not; parallel segments
    never meet here: a segment sliding along an edge meets the edges at its ends instead)."""
    ex = bx - ax
    ey = by - ay
    den = dx * ey - dy * ex
    if den == 0.0:
        return _NO_HIT
    wx = ax - px
    wy = ay - py
    sn = wx * ey - wy * ex
    un = wx * dy - wy * dx
    if den < 0.0:
        den = -den
        sn = -sn
        un = -un
    if sn < 0.0 or sn > den or un < 0.0 or un > den:
        return _NO_HIT
    return sn / den


@_jit
def _crosses_right(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> bool:
    """Does the horizontal half-line from p to +x cross edge a-b (the even-odd rule's test)?"""
    if (ay > py) == (by > py):
        return False
    return px < ax + (py - ay) * (bx - ax) / (by - ay)


@_jit
def polygon_contains(px: float, py: float, edges, e0: int, e1: int) -> bool:
    """Is p inside the polygon of edges[e0:e1] (even-odd over every ring; the boundary is either)?"""
    inside = False
    for e in range(e0, e1):
        if _crosses_right(px, py, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]):
            inside = not inside
    return inside


@_jit
def polygon_first_contact(px: float, py: float, dx: float, dy: float, edges, e0: int, e1: int) -> float:
    """First s in [0, 1] where p + s d meets the polygon of edges[e0:e1]: 0 when p is inside, 2
    when the segment stays outside. A ray of range L is the segment d = L u (range s L)."""
    inside = False
    s_hit = _NO_HIT
    for e in range(e0, e1):
        ax = edges[e, 0]
        ay = edges[e, 1]
        bx = edges[e, 2]
        by = edges[e, 3]
        if _crosses_right(px, py, ax, ay, bx, by):
            inside = not inside
        s = segment_edge_crossing(px, py, dx, dy, ax, ay, bx, by)
        if s < s_hit:
            s_hit = s
    return 0.0 if inside else s_hit


@_jit
def polygon_signed_distance(px: float, py: float, edges, e0: int, e1: int) -> float:
    """Distance from p to the polygon's boundary, negative inside (as |p - c| - R of a circle)."""
    inside = False
    best = np.inf
    for e in range(e0, e1):
        ax = edges[e, 0]
        ay = edges[e, 1]
        bx = edges[e, 2]
        by = edges[e, 3]
        if _crosses_right(px, py, ax, ay, bx, by):
            inside = not inside
        best = min(best, point_segment_distance(px, py, ax, ay, bx, by))
    return -best if inside else best


@_jit
def polygon_segment_clearance(px: float, py: float, dx: float, dy: float, edges, e0: int, e1: int) -> float:
    """Smallest distance from the segment p + s d (s in [0, 1]) to the polygon: 0 when they meet,
    negative (p's depth) when p starts inside."""
    inside = False
    best = np.inf
    qx = px + dx
    qy = py + dy
    for e in range(e0, e1):
        ax = edges[e, 0]
        ay = edges[e, 1]
        bx = edges[e, 2]
        by = edges[e, 3]
        if _crosses_right(px, py, ax, ay, bx, by):
            inside = not inside
        if best > 0.0 and segment_edge_crossing(px, py, dx, dy, ax, ay, bx, by) <= 1.0:
            best = 0.0
        if best > 0.0:
            best = min(best, point_segment_distance(px, py, ax, ay, bx, by),
                       point_segment_distance(qx, qy, ax, ay, bx, by),
                       point_segment_distance(ax, ay, px, py, qx, qy),
                       point_segment_distance(bx, by, px, py, qx, qy))
    if inside:
        return polygon_signed_distance(px, py, edges, e0, e1)  # negative: the depth of p
    return best


@_jit
def _circle_skips(px: float, py: float, dx: float, dy: float, cx: float, cy: float, r: float) -> bool:
    """Does the segment p + s d keep at least r from c (so it cannot meet a polygon inside that circle)?"""
    fx = px - cx
    fy = py - cy
    a = dx * dx + dy * dy
    s = 0.0
    if a > 0.0:
        s = min(1.0, max(0.0, -(fx * dx + fy * dy) / a))
    gx = fx + s * dx
    gy = fy + s * dy
    return gx * gx + gy * gy > r * r


# ---------------------------------------------------------------------------------------------
# Per-env functions on a batch's arrays (env i): what the step and the observation call.


@_jit
def layout_first_contact(i, px, py, dx, dy, poly_edges, poly_first, poly_bound) -> float:
    """First s in [0, 1] where env i's step p + s d meets any of its polygons (2: none)."""
    s_hit = _NO_HIT
    edges = poly_edges[i]
    for p in range(poly_bound.shape[1]):
        r = poly_bound[i, p, 2]
        if r <= 0.0 or _circle_skips(px, py, dx, dy, poly_bound[i, p, 0], poly_bound[i, p, 1], r):
            continue
        s_hit = min(s_hit, polygon_first_contact(px, py, dx, dy, edges, poly_first[i, p], poly_first[i, p + 1]))
    return s_hit


@_jit
def layout_clearance(i, px, py, dx, dy, poly_edges, poly_first, poly_bound, below: float) -> float:
    """The smaller of ``below`` and the closest approach of env i's segment p + s d to its polygons.

    Two passes, so that few polygons cost their edges: the distance to each polygon's first vertex
    bounds its clearance from above, the distance to its enclosing circle from below; only the
    polygons whose lower bound beats the best upper bound are measured exactly."""
    best = below
    edges = poly_edges[i]
    qx = px + dx
    qy = py + dy
    for p in range(poly_bound.shape[1]):  # 1. upper bounds
        if poly_bound[i, p, 2] > 0.0:
            e = poly_first[i, p]
            best = min(best, point_segment_distance(edges[e, 0], edges[e, 1], px, py, qx, qy))
    for p in range(poly_bound.shape[1]):  # 2. exact where the lower bound is below the best
        r = poly_bound[i, p, 2]
        if r <= 0.0:
            continue
        if point_segment_distance(poly_bound[i, p, 0], poly_bound[i, p, 1], px, py, qx, qy) - r >= best:
            continue
        best = min(best, polygon_segment_clearance(px, py, dx, dy, edges, poly_first[i, p], poly_first[i, p + 1]))
    return best


@_jit
def _edges_first_crossing(px, py, dx, dy, edges, e0, e1) -> float:
    """The first s in [0, 1] where p + s d crosses one of edges[e0:e1] (2: none), p outside."""
    s_hit = _NO_HIT
    for e in range(e0, e1):
        s = segment_edge_crossing(px, py, dx, dy, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3])
        if s < s_hit:
            s_hit = s
    return s_hit


@_jit
def layout_rays(i, x, y, cb, sb, ray_cos, ray_sin, big_l, poly_edges, poly_first, poly_bound,
                obs, col0, vel0, rich, close0=-1, speed_frac=0.0) -> None:
    """Shorten env i's ray ranges (obs[i, col0 + r], raw metres) to its polygons; a polygon is
    static, so a ray it ends sets the ray's threat-velocity slots (rich observation) to zero and,
    with closing speeds observed (``close0`` >= 0), its closing speed to the UAV's own speed along
    the ray (``speed_frac``: the UAV's speed over the maximum speed).
    Whether the UAV is inside a polygon (every ray 0) is asked once per polygon, not per ray."""
    edges = poly_edges[i]
    for p in range(poly_bound.shape[1]):
        r_b = poly_bound[i, p, 2]
        if r_b <= 0.0:
            continue
        cx = poly_bound[i, p, 0]
        cy = poly_bound[i, p, 1]
        if (x - cx) * (x - cx) + (y - cy) * (y - cy) >= (big_l + r_b) * (big_l + r_b):
            continue
        e0 = poly_first[i, p]
        e1 = poly_first[i, p + 1]
        inside = -1  # not yet asked
        for r in range(ray_cos.shape[0]):
            ux = cb * ray_cos[r] - sb * ray_sin[r]
            uy = sb * ray_cos[r] + cb * ray_sin[r]
            reach = obs[i, col0 + r]
            if reach <= 0.0 or _circle_skips(x, y, ux * reach, uy * reach, cx, cy, r_b):
                continue
            if inside < 0:
                inside = 1 if polygon_contains(x, y, edges, e0, e1) else 0
            s = 0.0 if inside == 1 else _edges_first_crossing(x, y, ux * big_l, uy * big_l, edges, e0, e1)
            if s <= 1.0 and s * big_l < reach:
                obs[i, col0 + r] = s * big_l
                if rich:
                    obs[i, vel0 + 2 * r] = 0.0
                    obs[i, vel0 + 2 * r + 1] = 0.0
                if close0 >= 0:
                    obs[i, close0 + r] = speed_frac * (cb * ux + sb * uy)


@_jit
def layout_signed_distance(i, p, x, y, poly_edges, poly_first, poly_bound, beyond: float) -> float:
    """Signed distance from (x, y) to env i's polygon p, or ``beyond`` itself when its enclosing
    circle already lies that far (the avoidance bookkeeping only asks "within the engage range?")."""
    fx = x - poly_bound[i, p, 0]
    fy = y - poly_bound[i, p, 1]
    reach = beyond + poly_bound[i, p, 2]
    if reach >= 0.0 and fx * fx + fy * fy >= reach * reach:
        return beyond
    return polygon_signed_distance(x, y, poly_edges[i], poly_first[i, p], poly_first[i, p + 1])


@_jit
def layout_start(i, x, y, poly_edges, poly_first, poly_bound, poly_engaged, poly_avoided, engage) -> None:
    """The polygons' avoidance bookkeeping after a reset, as the circles': a polygon already
    within the engage range at the start never pays R_p (marked avoided without a reward)."""
    for p in range(poly_bound.shape[1]):
        poly_engaged[i, p] = False
        poly_avoided[i, p] = (poly_bound[i, p, 2] > 0.0
                              and layout_signed_distance(i, p, x, y, poly_edges, poly_first, poly_bound,
                                                         engage) < engage)


@_jit
def layout_avoidance(i, x, y, poly_edges, poly_first, poly_bound, poly_engaged, poly_avoided, engage,
                     arrived) -> int:
    """The polygons' part of R_p after a step ending at (x, y), as the circles': a polygon whose
    edge comes within the engage range is engaged; an engaged one is avoided when left behind
    beyond the range, or on arrival. Returns how many were avoided in this step."""
    n = 0
    for p in range(poly_bound.shape[1]):
        if poly_bound[i, p, 2] <= 0.0 or poly_avoided[i, p]:
            continue
        edge = layout_signed_distance(i, p, x, y, poly_edges, poly_first, poly_bound, engage)
        if edge < engage:
            poly_engaged[i, p] = True
        if poly_engaged[i, p] and (edge >= engage or arrived):
            poly_avoided[i, p] = True
            n += 1
    return n


# ---------------------------------------------------------------------------------------------
# Packing.

Ring = tuple[tuple[float, float], ...]


def pack_polygons(polygons, n_slots: int | None = None, n_edges: int | None = None):
    """Edge arrays of a list of polygons, each ``(shell, holes)`` of vertex rings (open: the last
    vertex joins the first). Returns (edges (E, 4), first (P + 1,), bound (P, 3)), padded to
    ``n_slots`` polygons and ``n_edges`` edges (at least one of each, so a layout without polygons
    still has arrays of the right rank)."""
    rings_of = [[shell, *holes] for shell, holes in polygons]
    total = sum(len(ring) for rings in rings_of for ring in rings)
    n_p = max(1, len(polygons) if n_slots is None else n_slots)
    n_e = max(1, total if n_edges is None else n_edges)
    if len(polygons) > n_p or total > n_e:
        raise ValueError(f"{len(polygons)} polygons of {total} edges do not fit {n_p} slots of {n_e} edges")
    edges = np.zeros((n_e, 4))
    first = np.zeros(n_p + 1, dtype=np.int64)
    bound = np.zeros((n_p, 3))
    e = 0
    for p, rings in enumerate(rings_of):
        first[p] = e
        for ring in rings:
            v = np.asarray(ring, dtype=np.float64)
            edges[e:e + len(v), 0:2] = v
            edges[e:e + len(v), 2:4] = np.roll(v, -1, axis=0)
            e += len(v)
        shell = np.asarray(rings[0], dtype=np.float64)
        centre = 0.5 * (shell.min(axis=0) + shell.max(axis=0))
        radius = float(np.max(np.hypot(shell[:, 0] - centre[0], shell[:, 1] - centre[1])))
        # a hair larger, so that rounding in the culling test never skips a polygon that matters
        bound[p] = (centre[0], centre[1], radius * (1.0 + 1e-9) + 1e-9)
    first[len(rings_of):] = e
    return edges, first, bound


# ---------------------------------------------------------------------------------------------
# Solvability on a grid (generated polygon clutter, fixed maps with polygons).


@_jit
def _keeps(px, py, centres, radii, edges, first, bound, reach) -> bool:
    """Does point p keep at least ``reach`` from every circle edge and every polygon?"""
    for k in range(radii.shape[0]):
        if radii[k] > 0.0 and math.hypot(px - centres[k, 0], py - centres[k, 1]) - radii[k] < reach:
            return False
    for p in range(bound.shape[0]):
        r = bound[p, 2]
        if r <= 0.0 or math.hypot(px - bound[p, 0], py - bound[p, 1]) - r >= reach:
            continue
        if polygon_signed_distance(px, py, edges, first[p], first[p + 1]) < reach:
            return False
    return True


@_jit
def _segment_keeps(px, py, dx, dy, centres, radii, edges, first, bound, reach) -> bool:
    """Does the segment p + s d keep at least ``reach`` from every circle edge and every polygon?"""
    for k in range(radii.shape[0]):
        if radii[k] > 0.0:
            fx = px - centres[k, 0]
            fy = py - centres[k, 1]
            a = dx * dx + dy * dy
            s = 0.0 if a == 0.0 else min(1.0, max(0.0, -(fx * dx + fy * dy) / a))
            if math.hypot(fx + s * dx, fy + s * dy) - radii[k] < reach:
                return False
    for p in range(bound.shape[0]):
        if bound[p, 2] > 0.0 and polygon_segment_clearance(px, py, dx, dy, edges, first[p], first[p + 1]) < reach:
            return False
    return True


@_jit
def mark_cells_near(blocked, edges, first, bound, cell, within) -> None:
    """Mark the cells (a, b) of ``blocked`` whose centre ((a + 0.5) cell, (b + 0.5) cell) has a signed
    distance below ``within`` to one of the polygons (one env's edges, first and bound)."""
    nx = blocked.shape[0]
    ny = blocked.shape[1]
    for p in range(bound.shape[0]):
        r = bound[p, 2]
        if r <= 0.0:
            continue
        reach = r + max(within, 0.0)
        cx = bound[p, 0]
        cy = bound[p, 1]
        for a in range(max(0, int((cx - reach) / cell) - 1), min(nx, int((cx + reach) / cell) + 2)):
            for b in range(max(0, int((cy - reach) / cell) - 1), min(ny, int((cy + reach) / cell) + 2)):
                gx = (a + 0.5) * cell
                gy = (b + 0.5) * cell
                if (not blocked[a, b] and math.hypot(gx - cx, gy - cy) < reach
                        and polygon_signed_distance(gx, gy, edges, first[p], first[p + 1]) < within):
                    blocked[a, b] = True


@_jit
def grid_path_exists(sx, sy, tx, ty, centres, radii, edges, first, bound, arena_x, arena_y, cell, margin) -> bool:
    """Can the start reach the target keeping ``margin`` from every circle and polygon? Decided on a
    grid, as ``scenario.path_exists`` decides it for circles alone: a cell is free when its centre
    keeps the margin; start and target must keep it, and each joins the grid at a free cell among
    its own and the eight around it that it reaches in a straight line keeping the margin; between
    cells the path is a 4-connected chain of free cells (a flood fill)."""
    if not (_keeps(sx, sy, centres, radii, edges, first, bound, margin)
            and _keeps(tx, ty, centres, radii, edges, first, bound, margin)):
        return False
    nx = max(1, int(math.floor(arena_x / cell + 0.5)))
    ny = max(1, int(math.floor(arena_y / cell + 0.5)))
    blocked = np.zeros((nx, ny), np.bool_)
    for k in range(radii.shape[0]):
        if radii[k] <= 0.0:
            continue
        reach = radii[k] + margin
        cx = centres[k, 0]
        cy = centres[k, 1]
        for a in range(max(0, int((cx - reach) / cell) - 1), min(nx, int((cx + reach) / cell) + 2)):
            for b in range(max(0, int((cy - reach) / cell) - 1), min(ny, int((cy + reach) / cell) + 2)):
                if math.hypot((a + 0.5) * cell - cx, (b + 0.5) * cell - cy) < reach:
                    blocked[a, b] = True
    mark_cells_near(blocked, edges, first, bound, cell, margin)
    # the flood fill from the start's entry cells; the target's entry cells are marked first
    goal = np.zeros((nx, ny), np.bool_)
    seen = np.zeros((nx, ny), np.bool_)
    queue = np.empty(nx * ny, np.int64)
    head = 0
    tail = 0
    for which in range(2):
        px = sx if which == 0 else tx
        py = sy if which == 0 else ty
        pi = min(nx - 1, max(0, int(px / cell)))
        pj = min(ny - 1, max(0, int(py / cell)))
        for a in range(max(0, pi - 1), min(nx, pi + 2)):
            for b in range(max(0, pj - 1), min(ny, pj + 2)):
                if blocked[a, b]:
                    continue
                gx = (a + 0.5) * cell
                gy = (b + 0.5) * cell
                if not _segment_keeps(px, py, gx - px, gy - py, centres, radii, edges, first, bound, margin):
                    continue
                if which == 1:
                    goal[a, b] = True
                elif not seen[a, b]:
                    seen[a, b] = True
                    queue[tail] = a * ny + b
                    tail += 1
    while head < tail:
        c = queue[head]
        head += 1
        a = c // ny
        b = c - a * ny
        if goal[a, b]:
            return True
        for m in range(4):
            a2 = a + (1 if m == 0 else -1 if m == 1 else 0)
            b2 = b + (1 if m == 2 else -1 if m == 3 else 0)
            if 0 <= a2 < nx and 0 <= b2 < ny and not blocked[a2, b2] and not seen[a2, b2]:
                seen[a2, b2] = True
                queue[tail] = a2 * ny + b2
                tail += 1
    return False


def unpack_polygons(edges: np.ndarray, first: np.ndarray, bound: np.ndarray) -> list[tuple[Ring, list[Ring]]]:
    """The (shell, holes) rings of one env's packed polygons (slots with r = 0 left out): the
    inverse of ``pack_polygons``. A ring ends at the edge that returns to its first vertex."""
    out = []
    for p in range(bound.shape[0]):
        if bound[p, 2] <= 0.0:
            continue
        rings: list[Ring] = []
        ring: list[tuple[float, float]] = []
        for e in range(int(first[p]), int(first[p + 1])):
            ring.append((float(edges[e, 0]), float(edges[e, 1])))
            if edges[e, 2] == ring[0][0] and edges[e, 3] == ring[0][1]:
                rings.append(tuple(ring))
                ring = []
        out.append((rings[0], rings[1:]))
    return out
