"""The polygon geometry of the physics core against shapely (GEOS), an independent oracle.

Polygons are drawn star-shaped around a centre (convex when the radii are equal-ish, concave when
they vary, some with a hole, up to 40 vertices), and thin walls for the tunnelling cases. For each
case: the swept first contact of a segment (where the segment first meets the polygon, shapely's
intersection measured from the start), the ray range, the signed point distance and the segment's
clearance. The layout functions (several polygons, with the enclosing-circle culling) are checked
against the union of the same polygons.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from hppo_uav.world.polygons import (
    layout_clearance,
    layout_first_contact,
    layout_rays,
    layout_signed_distance,
    pack_polygons,
    polygon_first_contact,
    polygon_segment_clearance,
    polygon_signed_distance,
)

N_CASES = 10_000
N_TUNNEL = 2_000
N_LAYOUTS = 150
TOL = 1e-6


def _star(rng, centre, r_mean, n, concave):
    angles = np.sort(rng.uniform(0, 2 * math.pi, n))
    angles += np.arange(n) * 1e-3  # distinct angles, so the ring is simple
    radii = r_mean * (rng.uniform(0.3, 1.0, n) if concave else rng.uniform(0.9, 1.0, n))
    return np.column_stack([centre[0] + radii * np.cos(angles), centre[1] + radii * np.sin(angles)]), radii.min()


def _polygon(rng):
    """One random polygon as ((shell, holes), shapely Polygon); drawn again until valid (a hole
    may cross a shell whose vertices leave a wide angular gap)."""
    while True:
        rings, poly = _draw_polygon(rng)
        if poly.is_valid:
            return rings, poly


def _draw_polygon(rng):
    c = rng.uniform(100, 900, 2)
    r = rng.uniform(5, 120)
    n = int(rng.integers(3, 41))
    shell, r_min = _star(rng, c, r, n, concave=rng.random() < 0.6)
    holes = []
    if rng.random() < 0.3 and n >= 5:
        hole, _ = _star(rng, c, 0.5 * r_min, int(rng.integers(3, 9)), concave=False)
        holes.append(hole[::-1])
    return (shell, holes), Polygon(shell, holes)


def _segment_near(rng, poly, reach):
    """A start near the polygon (inside or out) and a displacement of up to ``reach``."""
    minx, miny, maxx, maxy = poly.bounds
    pad = 0.3 * max(maxx - minx, maxy - miny) + 5
    p = rng.uniform([minx - pad, miny - pad], [maxx + pad, maxy + pad])
    centre = np.array(poly.centroid.coords[0])
    toward = math.atan2(*(centre - p)[::-1])
    ang = toward + (rng.uniform(-0.8, 0.8) if rng.random() < 0.7 else rng.uniform(-math.pi, math.pi))
    length = rng.uniform(0, reach) if rng.random() > 0.02 else 0.0
    return p, length * np.array([math.cos(ang), math.sin(ang)])


def _oracle_contact(poly, p, d):
    """shapely's first contact parameter of p + s d with poly (2 when none)."""
    seg = LineString([p, p + d]) if np.any(d != 0) else Point(p)
    if not seg.intersects(poly):
        return 2.0
    length = float(np.hypot(*d))
    if length == 0.0:
        return 0.0
    return Point(p).distance(seg.intersection(poly)) / length


def test_swept_contact_ray_and_distances_match_shapely(oracle_cases):
    rng = np.random.default_rng(7)
    worst = {"contact": 0.0, "ray": 0.0, "distance": 0.0, "clearance": 0.0}
    hits = 0
    for _ in range(N_CASES):
        rings, poly = _polygon(rng)
        edges, first, _ = pack_polygons([rings])
        e0, e1 = int(first[0]), int(first[1])
        p, d = _segment_near(rng, poly, 60.0)
        # swept contact of the step
        s = polygon_first_contact(p[0], p[1], d[0], d[1], edges, e0, e1)
        want = _oracle_contact(poly, p, d)
        assert (s <= 1.0) == (want <= 1.0), (p, d, s, want)
        if want <= 1.0:
            hits += 1
            worst["contact"] = max(worst["contact"], abs(s - want) * float(np.hypot(*d)))
        # ray of range 200 m along d's direction
        ang = math.atan2(d[1], d[0]) if np.any(d != 0) else 0.0
        ray = 200.0 * np.array([math.cos(ang), math.sin(ang)])
        s_ray = polygon_first_contact(p[0], p[1], ray[0], ray[1], edges, e0, e1)
        want_ray = _oracle_contact(poly, p, ray)
        got_range = 200.0 * min(s_ray, 1.0)
        want_range = 200.0 * min(want_ray, 1.0)
        worst["ray"] = max(worst["ray"], abs(got_range - want_range))
        # signed distance of the start
        sd = polygon_signed_distance(p[0], p[1], edges, e0, e1)
        want_sd = poly.boundary.distance(Point(p)) * (-1.0 if poly.contains(Point(p)) else 1.0)
        worst["distance"] = max(worst["distance"], abs(sd - want_sd))
        # clearance of the segment (shapely: 0 when they meet)
        cl = polygon_segment_clearance(p[0], p[1], d[0], d[1], edges, e0, e1)
        seg = LineString([p, p + d]) if np.any(d != 0) else Point(p)
        worst["clearance"] = max(worst["clearance"], abs(max(cl, 0.0) - seg.distance(poly)))
        assert (cl < 0.0) == poly.contains(Point(p))
    for name, err in worst.items():
        assert err < TOL, (name, err)
    assert hits > N_CASES // 5  # the cases do exercise contact
    oracle_cases["polygon swept contact, ray range, distance, clearance"] += 4 * N_CASES


def test_thin_walls_do_not_let_a_step_tunnel(oracle_cases):
    """15 m steps across walls 0.2-2 m thick with both end points outside: always a contact, at
    shapely's point."""
    rng = np.random.default_rng(8)
    for _ in range(N_TUNNEL):
        c = rng.uniform(200, 800, 2)
        phi = rng.uniform(-math.pi, math.pi)
        t = np.array([math.cos(phi), math.sin(phi)])
        nrm = np.array([-t[1], t[0]])
        thick = rng.uniform(0.2, 2.0)
        half = 40.0
        shell = [c - half * t - 0.5 * thick * nrm, c + half * t - 0.5 * thick * nrm,
                 c + half * t + 0.5 * thick * nrm, c - half * t + 0.5 * thick * nrm]
        poly = Polygon(shell)
        along = rng.uniform(-30, 30)
        tilt = rng.uniform(-1.2, 1.2)
        u = math.cos(tilt) * nrm + math.sin(tilt) * t
        before = rng.uniform(0.5, 15.0 - thick / max(math.cos(tilt), 1e-3) - 0.5) if rng.random() < 0.9 else 1.0
        p = c + along * t - (0.5 * thick / math.cos(tilt) + before) * u
        d = 15.0 * u
        edges, first, _ = pack_polygons([(shell, [])])
        s = polygon_first_contact(p[0], p[1], d[0], d[1], edges, 0, int(first[1]))
        want = _oracle_contact(poly, p, d)
        crosses = not poly.contains(Point(p + d)) and want <= 1.0
        assert s <= 1.0 and want <= 1.0, (p, d, thick)
        assert abs(s - want) * 15.0 < TOL
        oracle_cases["polygon tunnelling (thin walls)"] += 1
        assert crosses or poly.contains(Point(p + d))


def test_layout_functions_match_the_union(oracle_cases):
    """Several polygons in one env's arrays (with the culling by enclosing circles), against the
    union of the same polygons; env 1 of a batch of 2, so the env index is exercised."""
    rng = np.random.default_rng(9)
    n_rays = 9
    offsets = np.linspace(-math.pi / 2, math.pi / 2, n_rays)
    ray_cos, ray_sin = np.cos(offsets), np.sin(offsets)
    big_l = 200.0
    for _ in range(N_LAYOUTS):
        made = [_polygon(rng) for _ in range(int(rng.integers(1, 8)))]
        union = shapely.union_all([m[1] for m in made])
        rings = [m[0] for m in made]
        edges, first, bound = pack_polygons(rings, n_slots=10, n_edges=400)
        pe, pf, pb = np.stack([edges * 0, edges]), np.stack([first * 0, first]), np.stack([bound * 0, bound])
        for _ in range(10):
            p, d = _segment_near(rng, made[int(rng.integers(len(made)))][1], 60.0)
            s = layout_first_contact(1, p[0], p[1], d[0], d[1], pe, pf, pb)
            want = _oracle_contact(union, p, d)
            assert (s <= 1.0) == (want <= 1.0)
            if want <= 1.0:
                assert abs(s - want) * np.hypot(*d) < TOL
            cl = layout_clearance(1, p[0], p[1], d[0], d[1], pe, pf, pb, np.inf)
            seg = LineString([p, p + d]) if np.any(d != 0) else Point(p)
            assert abs(max(cl, 0.0) - seg.distance(union)) < TOL
            # the rays from p, heading b
            b = rng.uniform(-math.pi, math.pi)
            obs = np.full((2, 5 + 3 * n_rays), big_l)
            layout_rays(1, p[0], p[1], math.cos(b), math.sin(b), ray_cos, ray_sin, big_l, pe, pf, pb,
                        obs, 5, 5 + n_rays, True)
            for r in range(n_rays):
                u = np.array([math.cos(b + offsets[r]), math.sin(b + offsets[r])])
                want_r = big_l * min(1.0, _oracle_contact(union, p, big_l * u))
                assert abs(obs[1, 5 + r] - want_r) < TOL
            # signed distance to each polygon, where within the engage range
            for k, (_, poly) in enumerate(made):
                sd = layout_signed_distance(1, k, p[0], p[1], pe, pf, pb, 50.0)
                want_sd = poly.boundary.distance(Point(p)) * (-1.0 if poly.contains(Point(p)) else 1.0)
                assert (sd < 50.0) == (want_sd < 50.0)
                if want_sd < 50.0:
                    assert abs(sd - want_sd) < TOL
            oracle_cases["polygon layouts (union of up to 7)"] += 4 + n_rays
