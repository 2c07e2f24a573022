"""The geometry primitives of the physics core against independent oracles.

shapely (GEOS) decides segment-circle contact, closest approach and ray-circle hits in world
coordinates; moving threats are checked against dense time sampling of both motions; the angle
wrap against modular arithmetic. Cases are drawn with numpy (fixed seeds), the primitives are
called one case at a time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from hppo_uav import ManeuverEnv, ManeuverVectorEnv, Threat
from hppo_uav.world.physics import (
    EVENT_NAMES,
    ray_circle_distance,
    segment_first_contact,
    segment_min_distance,
    wrap_angle,
)
from hppo_uav.world.scenario import FixedMap

N_STATIC = 12_000
N_TUNNEL = 4_000
N_RAYS = 10_000
N_MOVING = 3_000
BOUNDARY_EPS = 1e-9


def open_map(start, speed, static=()):
    """A fixed map in the paper's arena, heading along +x, target far away."""
    return FixedMap(start_xy_m=start, target_xy_m=(900.0, 300.0), heading_deg=0.0, speed_mps=speed,
                    static_threats=tuple(Threat(*t) for t in static))


def _unit(angle):
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _static_cases(rng):
    """Segments near circles: starts inside and outside, toward and across, zero length included."""
    n = N_STATIC
    c = rng.uniform([0, 0], [1000, 600], size=(n, 2))
    r = rng.uniform(10, 200, n)
    theta = rng.uniform(-math.pi, math.pi, n)
    rho = r + rng.uniform(-0.3, 1.0, n) * np.where(rng.random(n) < 0.5, 40.0, r)
    rho = np.maximum(rho, 0.0)
    p = c + rho[:, None] * _unit(theta)
    toward = theta + math.pi
    spread = np.where(rng.random(n) < 0.7, rng.uniform(-0.9, 0.9, n), rng.uniform(-math.pi, math.pi, n))
    length = rng.uniform(0, 30, n)
    length[rng.random(n) < 0.02] = 0.0
    d = length[:, None] * _unit(toward + spread)
    return p, d, c, r


def _tunnel_cases(rng):
    """15 m segments across a 10 m circle: offsets from the centre line up to 12 m, any shift."""
    n = N_TUNNEL
    c = rng.uniform([100, 100], [900, 500], size=(n, 2))
    r = np.full(n, 10.0)
    phi = rng.uniform(-math.pi, math.pi, n)
    t = _unit(phi)
    nrm = _unit(phi + math.pi / 2)
    h = rng.uniform(0, 12, n)
    shift = rng.uniform(-10, 10, n)
    # Half of them built to tunnel: offset h in (6.62, 10) and a shift that keeps both end points
    # outside, |shift| <= 7.5 - sqrt(R^2 - h^2).
    built = rng.random(n) < 0.5
    h[built] = rng.uniform(6.62, 10.0, built.sum())
    room = 7.5 - np.sqrt(100.0 - h[built] ** 2)
    shift[built] = rng.uniform(-1, 1, built.sum()) * room
    mid = c + h[:, None] * nrm + shift[:, None] * t
    p = mid - 7.5 * t
    d = 15.0 * t
    return p, d, c, r


def _shapely_segments(p, d):
    return shapely.linestrings(np.stack([p, p + d], axis=1))


def _check_static(p, d, c, r):
    """Compare both primitives with shapely; return (#checked, #boundary-skipped, contact mask)."""
    segs = _shapely_segments(p, d)
    oracle_dist = shapely.distance(segs, shapely.points(c))
    n = len(r)
    s = np.empty(n)
    dmin = np.empty(n)
    for i in range(n):
        rx, ry = p[i, 0] - c[i, 0], p[i, 1] - c[i, 1]
        s[i] = segment_first_contact(rx, ry, d[i, 0], d[i, 1], r[i])
        dmin[i] = segment_min_distance(rx, ry, d[i, 0], d[i, 1])
    np.testing.assert_allclose(dmin, oracle_dist, rtol=0, atol=1e-9)
    keep = np.abs(oracle_dist - r) >= BOUNDARY_EPS
    oracle_hit = oracle_dist < r
    got_hit = s <= 1.0
    bad = np.flatnonzero(keep & (oracle_hit != got_hit))
    assert bad.size == 0, (
        f"{bad.size} contact decisions differ from shapely, e.g. p-c={p[bad[0]] - c[bad[0]]}, "
        f"d={d[bad[0]]}, R={r[bad[0]]}: shapely distance {oracle_dist[bad[0]]}, contact s={s[bad[0]]}")
    # s is the *first* contact: the point p + s d is on the circle (or p itself, inside it), and
    # the segment up to it stays out of the open disc.
    hit = np.flatnonzero(keep & got_hit)
    assert np.all((s[hit] >= 0.0) & (s[hit] <= 1.0))
    q = p[hit] + s[hit, None] * d[hit]
    dist_q = np.hypot(*(q - c[hit]).T)
    start_inside = np.hypot(*(p[hit] - c[hit]).T) < r[hit]
    assert np.all(s[hit][start_inside] == 0.0)
    out = ~start_inside
    np.testing.assert_allclose(dist_q[out], r[hit][out], rtol=0, atol=1e-6)
    before = shapely.distance(_shapely_segments(p[hit][out], s[hit][out, None] * d[hit][out]),
                              shapely.points(c[hit][out]))
    assert np.all(before >= r[hit][out] - 1e-6)
    return int(keep.sum()), int((~keep).sum()), oracle_hit & keep


def test_swept_static_contact_matches_shapely(oracle_cases):
    rng = np.random.default_rng(20250101)
    p, d, c, r = _static_cases(rng)
    checked, skipped, hit = _check_static(p, d, c, r)
    assert skipped < 0.001 * len(r)
    # The sample must contain both outcomes in quantity, or the comparison proves little.
    assert 0.2 * checked < hit.sum() < 0.8 * checked
    oracle_cases["segment_first_contact vs shapely (static)"] += checked
    oracle_cases["segment_min_distance vs shapely"] += len(r)


def test_swept_contact_catches_tunnelling(oracle_cases):
    rng = np.random.default_rng(7)
    p, d, c, r = _tunnel_cases(rng)
    checked, _, hit = _check_static(p, d, c, r)
    end_a = np.hypot(*(p - c).T)
    end_b = np.hypot(*(p + d - c).T)
    endpoints_outside = (end_a >= r) & (end_b >= r)
    tunnel = hit & endpoints_outside
    n_tunnel = int(tunnel.sum())
    # Both end points outside, the segment through the disc: an end-point test misses every one.
    endpoint_only = (end_a < r) | (end_b < r)
    assert not endpoint_only[tunnel].any()
    swept = np.array([segment_first_contact(*(p[i] - c[i]), *d[i], r[i]) <= 1.0
                      for i in np.flatnonzero(tunnel)])
    assert swept.all()
    assert n_tunnel >= 0.4 * len(r), f"only {n_tunnel} tunnelling cases in the sample"
    oracle_cases["segment_first_contact vs shapely (15 m steps, 10 m threat)"] += checked
    oracle_cases["segment_min_distance vs shapely"] += len(r)
    oracle_cases["(info) tunnelling cases among them"] += n_tunnel
    print(f"tunnelling cases: {n_tunnel} of {len(r)}")


def test_zero_length_segment_is_a_point_test():
    assert segment_first_contact(3.0, 4.0, 0.0, 0.0, 5.0) > 1.0  # on the circle: not inside
    assert segment_first_contact(3.0, 4.0, 0.0, 0.0, 5.0 + 1e-9) == 0.0
    assert segment_min_distance(3.0, 4.0, 0.0, 0.0) == 5.0


def test_tangent_segment_is_no_contact():
    # The segment y = 10 from x = -20 to 20 touches the circle of radius 10 only at (0, 10).
    assert segment_first_contact(-20.0, 10.0, 40.0, 0.0, 10.0) > 1.0
    assert segment_first_contact(-20.0, 10.0 - 1e-6, 40.0, 0.0, 10.0) <= 1.0
    assert segment_min_distance(-20.0, 10.0, 40.0, 0.0) == pytest.approx(10.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# Rays.


def _ray_oracle(p, u, c, r, big_l, chunk=500):
    """Distance from p to the first point of the ray segment inside the 2048-gon of the circle."""
    out = np.empty(len(r))
    for lo in range(0, len(r), chunk):
        sl = slice(lo, lo + chunk)
        lines = shapely.linestrings(np.stack([p[sl], p[sl] + big_l[sl, None] * u[sl]], axis=1))
        discs = shapely.buffer(shapely.points(c[sl]), r[sl], quad_segs=512)
        inter = shapely.intersection(lines, discs)
        dist = shapely.distance(shapely.points(p[sl]), inter)
        out[sl] = np.where(shapely.is_empty(inter), big_l[sl], dist)
    return out


def test_ray_circle_distance_matches_shapely(oracle_cases):
    rng = np.random.default_rng(11)
    n = N_RAYS
    p = rng.uniform([0, 0], [1000, 600], size=(n, 2))
    r = rng.uniform(10, 200, n)
    theta = rng.uniform(-math.pi, math.pi, n)
    rho = rng.uniform(0, 1, n) * (r + 250)
    c = p + rho[:, None] * _unit(theta)
    offset = np.where(rng.random(n) < 0.6, rng.uniform(-0.7, 0.7, n), rng.uniform(-math.pi, math.pi, n))
    u = _unit(theta + offset)
    big_l = np.where(rng.random(n) < 0.5, 200.0, rng.uniform(30, 400, n))
    oracle = _ray_oracle(p, u, c, r, big_l)
    got = np.array([ray_circle_distance(p[i, 0], p[i, 1], u[i, 0], u[i, 1], c[i, 0], c[i, 1], r[i], big_l[i])
                    for i in range(n)])
    rel = c - p
    perp = np.abs(rel[:, 0] * u[:, 1] - rel[:, 1] * u[:, 0])
    near_tangent = np.abs(perp - r) < 0.05
    near_edge = np.abs(rho - r) < 1e-3  # start on the polygon's sagitta band: inside is ambiguous
    skip = near_tangent | near_edge
    keep = ~skip
    err = np.abs(got - oracle)
    bad = np.flatnonzero(keep & (err > 0.05))
    assert bad.size == 0, (
        f"{bad.size} ray distances differ from shapely, e.g. p={p[bad[0]]}, u={u[bad[0]]}, c={c[bad[0]]}, "
        f"R={r[bad[0]]}, L={big_l[bad[0]]}: shapely {oracle[bad[0]]}, got {got[bad[0]]}")
    assert np.all((got >= 0) & (got <= big_l))
    assert skip.sum() < 0.01 * n, f"{skip.sum()} near-tangent cases skipped"
    inside = keep & (rho < r)
    hits = keep & ~inside & (oracle < big_l - 0.05)
    misses = keep & (oracle >= big_l - 1e-12)
    # All three outcomes occur in quantity.
    assert inside.sum() > 0.05 * n and hits.sum() > 0.2 * n and misses.sum() > 0.2 * n
    assert np.all(got[inside] == 0.0)
    oracle_cases["ray_circle_distance vs shapely"] += int(keep.sum())
    oracle_cases["(info) near-tangent rays skipped"] += int(skip.sum())


def test_observation_rays_match_shapely(oracle_cases):
    """The six readings of the observation are the nearest threat edge along each ray, per shapely."""
    env = ManeuverVectorEnv(8, "paper-15", seed=3)
    cfg = env.config
    offsets = cfg.ray_offsets_rad
    assert np.allclose(np.rad2deg(offsets), [0, 60, 120, 180, -120, -60])
    rng = np.random.default_rng(5)
    env.reset()
    n_checked = 0
    for _ in range(6):
        obs, *_ = env.step(rng.uniform(-1, 1, (8, 2)))
        for i in range(8):
            x, y = env.pos[i]
            b = env.heading[i]
            rad = env.threat_radius[i]
            live = rad > 0
            discs = shapely.union_all(shapely.buffer(shapely.points(env.threat_pos[i][live]), rad[live],
                                                     quad_segs=512))
            rel = env.threat_pos[i][live] - [x, y]
            for j, off in enumerate(offsets):
                u = np.array([math.cos(b + off), math.sin(b + off)])
                perp = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
                if np.any(np.abs(perp - rad[live]) < 0.05):
                    continue  # near-tangent: the 2048-gon is not the circle there
                ray = shapely.LineString([(x, y), (x + cfg.detection_range_m * u[0],
                                                   y + cfg.detection_range_m * u[1])])
                inter = ray.intersection(discs)
                want = cfg.detection_range_m if inter.is_empty else shapely.Point(x, y).distance(inter)
                assert obs[i, 5 + j] * cfg.detection_range_m == pytest.approx(want, abs=0.05)
                n_checked += 1
    oracle_cases["observation ray readings vs shapely"] += n_checked


# ---------------------------------------------------------------------------------------------
# Moving threats.


def _dense_min_distance(p0, vel_u, c0, vel_c, dt, n_samples=2000):
    """Sampled distance between a UAV and a threat centre both moving linearly over one step."""
    t = np.linspace(0.0, dt, n_samples + 1)
    rel = (p0 - c0)[:, None, :] + t[None, :, None] * (vel_u - vel_c)[:, None, :]
    return t, np.hypot(rel[..., 0], rel[..., 1])


def test_moving_threat_contact_matches_dense_sampling(oracle_cases):
    """The swept test in the threat's frame against sampling both motions in world coordinates."""
    rng = np.random.default_rng(99)
    n = N_MOVING
    dt = 1.0
    p0 = rng.uniform([0, 0], [1000, 600], size=(n, 2))
    v = rng.uniform(5, 15, n)
    beta = rng.uniform(-math.pi, math.pi, n)
    vel_u = v[:, None] * _unit(beta)
    r = rng.uniform(10, 200, n)
    ang = beta + rng.uniform(-1.0, 1.0, n)
    c0 = p0 + (r + rng.uniform(0.0, 45.0, n))[:, None] * _unit(ang)
    w = rng.uniform(0, 25, n)
    vel_c = w[:, None] * _unit(rng.uniform(-math.pi, math.pi, n))
    hits_got = np.empty(n, dtype=bool)
    s = np.empty(n)
    for i in range(n):
        d_rel = (vel_u[i] - vel_c[i]) * dt
        s[i] = segment_first_contact(p0[i, 0] - c0[i, 0], p0[i, 1] - c0[i, 1], d_rel[0], d_rel[1], r[i])
        hits_got[i] = s[i] <= 1.0
    checked = 0
    moving_matters = 0
    for lo in range(0, n, 500):
        sl = slice(lo, lo + 500)
        t, dist = _dense_min_distance(p0[sl], vel_u[sl], c0[sl], vel_c[sl], dt)
        dmin = dist.min(axis=1)
        keep = np.abs(dmin - r[sl]) >= 1e-3
        oracle = dmin < r[sl]
        got = hits_got[sl]
        bad = np.flatnonzero(keep & (oracle != got))
        assert bad.size == 0, f"{bad.size} moving-threat contacts differ from dense sampling"
        # The first sampled time inside the disc brackets the contact parameter.
        for j in np.flatnonzero(keep & oracle):
            k = int(np.argmax(dist[j] < r[sl][j]))
            s_j = s[lo + j] * dt
            assert (t[k - 1] if k > 0 else 0.0) - 1e-9 <= s_j <= t[k] + 1e-9
        # Cases where a static reading (threat frozen at c0) would decide differently.
        _, dist_static = _dense_min_distance(p0[sl], vel_u[sl], c0[sl], 0 * vel_c[sl], dt)
        moving_matters += int((keep & ((dist_static.min(axis=1) < r[sl]) != oracle)).sum())
        checked += int(keep.sum())
    assert moving_matters > 0.03 * n
    oracle_cases["moving-threat contact vs dense sampling (primitive)"] += checked
    oracle_cases["(info) moving cases a frozen threat would decide differently"] += moving_matters


def _simulate_oracle(start, v, beta, c0, w, r, horizon, dt=1.0, samples=2000):
    """(first step with a contact, 1-based, or 0; the contact point), or None when a step comes
    within 1e-3 m of grazing the disc (ambiguous)."""
    vel_u = v * np.array([math.cos(beta), math.sin(beta)])
    for k in range(horizon):
        p_k = start + k * dt * vel_u
        c_k = c0 + k * dt * w
        t, dist = _dense_min_distance(p_k[None], vel_u[None], c_k[None], w[None], dt, samples)
        dist = dist[0]
        if abs(dist.min() - r) < 1e-3:
            return None
        if dist.min() < r:
            j = int(np.argmax(dist < r))
            return k + 1, p_k + t[j] * vel_u
    return 0, None


def test_moving_threat_collision_end_to_end(oracle_cases):
    """One moving threat ahead of the UAV, flying straight: the env's collision step and point
    against the dense-sampling oracle in world coordinates."""
    rng = np.random.default_rng(1234)
    horizon = 12
    n_cases = 0
    n_collide = 0
    n_moving_matters = 0
    attempts = 0
    while n_cases < 80:
        attempts += 1
        assert attempts < 2000
        v = rng.uniform(5, 15)
        beta = rng.uniform(-math.pi, math.pi)
        start = np.array([500.0, 300.0]) + rng.uniform(-50, 50, 2)
        r = rng.uniform(10, 60)
        ahead = rng.uniform(r + 5, r + 120)
        c0 = start + ahead * np.array([math.cos(beta + rng.uniform(-0.8, 0.8)),
                                       math.sin(beta + rng.uniform(-0.8, 0.8))])
        w = rng.uniform(0, 20) * np.array([math.cos(a := rng.uniform(-math.pi, math.pi)), math.sin(a)])
        # The threat must stay inside the arena (no reflection) and the start outside the disc.
        ends = c0 + np.arange(horizon + 1)[:, None] * w
        if np.any(ends < 0) or np.any(ends[:, 0] > 1000) or np.any(ends[:, 1] > 600):
            continue
        if np.hypot(*(start - c0)) <= r + 1e-3:
            continue
        res = _simulate_oracle(start, v, beta, c0, w, r, horizon)
        if res is None:
            continue
        step_hit, point = res
        static_res = _simulate_oracle(start, v, beta, c0, 0 * w, r, horizon)
        fm = FixedMap(start_xy_m=tuple(start), target_xy_m=(5.0, 5.0),  # > 500 m away
                      heading_deg=math.degrees(beta), speed_mps=v,
                      moving_threats=(Threat(c0[0], c0[1], r, w[0], w[1]),))
        env = ManeuverVectorEnv(1, fm)
        env.reset(seed=0)
        got_step = 0
        for k in range(1, horizon + 1):
            _, _, term, trunc, info = env.step(np.zeros((1, 2)))
            ev = EVENT_NAMES[int(info["event"][0])]
            if ev != "none":
                assert ev == "collision", f"case {n_cases}: unexpected event {ev}"
                assert term[0] and not trunc[0]
                got_step = k
                break
        assert got_step == step_hit, f"case {n_cases}: env collided at step {got_step}, oracle {step_hit}"
        if step_hit:
            n_collide += 1
            assert np.hypot(*(env.pos[0] - point)) <= v / 2000 + 1e-6
        if static_res is not None and static_res[0] != step_hit:
            n_moving_matters += 1
        n_cases += 1
    assert 0.2 * n_cases < n_collide < 0.9 * n_cases
    assert n_moving_matters >= 5
    oracle_cases["moving-threat collision vs dense sampling (env end to end)"] += n_cases


def test_env_catches_a_tunnelling_step():
    """A 15 m step whose end points are both outside a 10 m threat, through its middle."""
    # Segment (100, 300) -> (115, 300); centre (107.5, 308): end points 10.97 m away, closest 8 m.
    env = ManeuverEnv(open_map(start=(100, 300), speed=15, static=[(107.5, 308.0, 10.0)]))
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.zeros(2))
    assert info["event"] == "collision" and terminated and not truncated
    # Without the threat the same step is uneventful (the test can tell the two apart).
    env = ManeuverEnv(open_map(start=(100, 300), speed=15))
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.zeros(2))
    assert info["event"] == "none" and not terminated


# ---------------------------------------------------------------------------------------------
# Angle wrap.


def _check_wrap(a):
    got = np.array([wrap_angle(float(x)) for x in a])
    outside = np.flatnonzero(~((got > -math.pi) & (got <= math.pi)))
    outside = outside[np.argsort(np.abs(a[outside]), kind="stable")]  # smallest inputs first
    examples = ", ".join(f"wrap_angle({float(a[j])!r}) = {float(got[j])!r}" for j in outside[:3])
    assert outside.size == 0, f"{outside.size} results outside (-pi, pi]: {examples}"
    turns = (a - got) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-9)
    # Inside (-pi, pi] the wrap is the identity.
    inner = np.flatnonzero((a > -math.pi) & (a <= math.pi))
    changed = inner[got[inner] != a[inner]]
    examples = ", ".join(f"wrap_angle({float(a[j])!r}) = {float(got[j])!r}" for j in changed[:3])
    assert changed.size == 0, f"{changed.size} angles already in (-pi, pi] were changed: {examples}"


def test_wrap_angle_range_and_congruence(oracle_cases):
    rng = np.random.default_rng(3)
    a = np.concatenate([rng.uniform(-40, 40, 10_000), rng.uniform(-math.pi, math.pi, 2_000),
                        [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 3 * math.pi]])
    _check_wrap(a)
    assert wrap_angle(-math.pi) == math.pi and wrap_angle(math.pi) == math.pi
    oracle_cases["wrap_angle vs modular arithmetic (random)"] += len(a)


def test_wrap_angle_near_odd_multiples_of_pi(oracle_cases):
    """Odd multiples of pi and their neighbours a few ulps away: the boundary of the range."""
    edges = []
    for k in range(-15, 16, 2):
        lo = hi = k * math.pi
        edges.append(lo)
        for _ in range(4):
            lo = float(np.nextafter(lo, -np.inf))
            hi = float(np.nextafter(hi, np.inf))
            edges += [lo, hi]
    _check_wrap(np.array(edges))
    oracle_cases["wrap_angle vs modular arithmetic (edges)"] += len(edges)
