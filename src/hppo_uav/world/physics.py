"""The one physics core: a batch of UAVs stepped by compiled loops (numba), in place.

Everything that moves, senses, collides or scores lives here, once. The Gymnasium environments
(``hppo_uav.envs``) own the arrays and call these kernels; the single environment is a batch of one.

The state of a batch of N UAVs with up to K threat circles each is one ``WorldState`` (a
NamedTuple of arrays: pos, speed, heading, steps, target, threat_pos, threat_vel, threat_radius,
and the bookkeeping of the avoidance reward R_p, engaged and avoided; then the static polygon
threats, poly_*, and their bookkeeping); a step writes one
``StepOutputs`` (obs, reward, terms, cost, terminated, truncated, event, clearance). ``step_one``
steps one env of a batch; the batch kernels loop it over the envs, the planner flies its motions
with it.

Geometry is exact: a step flies the straight segment of eq. (4); each threat moves linearly during
the step, and contact is the first root of |relative segment| = R (swept test, so a 15 m step
cannot tunnel through a 10 m threat). Rays are exact ray-circle intersections. Polygon threats
(concave, with holes) sit beside the circles: their rays, swept contact (every edge tested: no
tunnelling through a thin wall), clearance and avoidance bookkeeping are the functions of
``hppo_uav.world.polygons``, called from the step below; a batch without polygons has one empty
slot, and its numbers are those of the circle world bit for bit.

With ``NUMBA_DISABLE_JIT=1`` the same code runs as plain Python (the benchmark's naive loop).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numba as nb
import numpy as np

from hppo_uav.world.config import TERM_NAMES, TRACKED_THREAT_FEATURES, WorldConfig
from hppo_uav.world.polygons import (
    layout_avoidance,
    layout_clearance,
    layout_first_contact,
    layout_rays,
    layout_start,
)

# Events that end an episode (info["event"]).
EV_NONE, EV_ARRIVAL, EV_COLLISION, EV_OUT_OF_BOUNDS, EV_TIMEOUT = 0, 1, 2, 3, 4
EVENT_NAMES = ("none", "arrival", "collision", "out_of_bounds", "timeout")

# The reward terms (unweighted) are TERM_NAMES (world/config.py), columns of StepOutputs.terms.
T_APPROACH, T_SAFETY, T_MOTION, T_THREATS, T_OUTCOME = (TERM_NAMES.index(name) for name in
                                                        ("approach", "safety", "motion", "threats", "outcome"))

# Layout of the parameter vector handed to the kernels; P_WEIGHTS + T_* is the weight of a term.
(P_DT, P_VMIN, P_VMAX, P_AMAX, P_WMAX, P_LATMAX, P_RANGE, P_MARGIN, P_ARRIVE, P_MAXSTEPS,
 P_WEIGHTS, _, _, _, _, P_AVOID, P_COLL, P_OOB, P_ARRBONUS, P_NOARR, P_TIMEPEN,
 P_ENGAGE, P_ARENA_X, P_ARENA_Y, P_SINCOS, P_O_TIME, P_O_RAYS, P_O_BORDER, P_O_VEL, P_O_CLOSE, P_O_TARGET,
 P_O_DIST, P_ALIGNED, P_TIMEOUT_FORFEITS, P_MOTION_GAIN, P_O_TRACK, P_TRACK_K, P_SIZE) = range(38)
# P_O_*: where each part of the observation starts (WorldConfig.observation_layout; -1: absent).



class WorldState(NamedTuple):
    """The state of a batch of N UAVs with up to K threat slots each (radius 0 marks an empty slot),
    as one tuple of arrays; the compiled kernels take it whole (numba types a NamedTuple of arrays).
    The first axis of every array is the env."""

    pos: np.ndarray
    """(N, 2) float64: position, m."""
    speed: np.ndarray
    """(N,) float64: speed, m/s."""
    heading: np.ndarray
    """(N,) float64: heading, rad in (-pi, pi]."""
    steps: np.ndarray
    """(N,) int64: steps flown in the episode."""
    target: np.ndarray
    """(N, 2) float64: the target's position, m."""
    threat_pos: np.ndarray
    """(N, K, 2) float64: threat centres, m."""
    threat_vel: np.ndarray
    """(N, K, 2) float64: threat velocities, m/s."""
    threat_radius: np.ndarray
    """(N, K) float64: threat radii, m (0: an empty slot)."""
    engaged: np.ndarray
    """(N, K) bool: the UAV came within the engage range of the threat (bookkeeping of R_p)."""
    avoided: np.ndarray
    """(N, K) bool: the threat was left behind, or never counts (bookkeeping of R_p)."""
    # The static polygon threats (``hppo_uav.world.polygons``): P polygon slots of E edges in all
    # per env; a batch without polygons has one empty slot of each.
    poly_edges: np.ndarray
    """(N, E, 4) float64: each edge's end points x0, y0, x1, y1, m (every ring closed, holes included)."""
    poly_first: np.ndarray
    """(N, P + 1) int64: polygon p owns edges poly_first[p] .. poly_first[p + 1] - 1."""
    poly_bound: np.ndarray
    """(N, P, 3) float64: each polygon's enclosing circle cx, cy, r, m (r = 0: an empty slot)."""
    poly_engaged: np.ndarray
    """(N, P) bool: the UAV came within the engage range of the polygon (bookkeeping of R_p)."""
    poly_avoided: np.ndarray
    """(N, P) bool: the polygon was left behind, or never counts (bookkeeping of R_p)."""

    @classmethod
    def zeros(cls, n: int, k: int, speed: float = 0.0, n_polygons: int = 0, n_edges: int = 0) -> WorldState:
        """A batch of n envs with k threat slots and room for n_polygons polygons of n_edges edges in
        all (one slot of each at least), all zero but the speed."""
        p, e = max(1, n_polygons), max(1, n_edges)
        return cls(np.zeros((n, 2)), np.full(n, float(speed)), np.zeros(n), np.zeros(n, np.int64), np.zeros((n, 2)),
                   np.zeros((n, k, 2)), np.zeros((n, k, 2)), np.zeros((n, k)), np.zeros((n, k), np.bool_),
                   np.zeros((n, k), np.bool_), np.zeros((n, e, 4)), np.zeros((n, p + 1), np.int64),
                   np.zeros((n, p, 3)), np.zeros((n, p), np.bool_), np.zeros((n, p), np.bool_))

    @property
    def polygons(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(poly_edges, poly_first, poly_bound): the polygons' geometry, as the generator draws it."""
        return self.poly_edges, self.poly_first, self.poly_bound


class StepOutputs(NamedTuple):
    """What a step writes for each of N envs (row i of each array: env i)."""

    obs: np.ndarray
    """(N, observation size) float32: the observation (layout: ``WorldConfig.observation_layout``)."""
    reward: np.ndarray
    """(N,) float32: the weighted reward."""
    terms: np.ndarray
    """(N, len(TERM_NAMES)) float32: the unweighted reward terms, in the order of TERM_NAMES."""
    cost: np.ndarray
    """(N,) float32: 1 when the keep-out margin was violated or the arena left."""
    terminated: np.ndarray
    """(N,) bool: arrival, collision or out of bounds."""
    truncated: np.ndarray
    """(N,) bool: the step limit."""
    event: np.ndarray
    """(N,) int8: the EV_* code of the step."""
    clearance: np.ndarray
    """(N,) float64: closest approach to a threat's edge during the step, m (inf without threats)."""

    @classmethod
    def zeros(cls, n: int, obs_size: int) -> StepOutputs:
        """Outputs of n envs with observations of obs_size numbers (``WorldConfig.observation_size``)."""
        return cls(np.zeros((n, obs_size), np.float32), np.zeros(n, np.float32),
                   np.zeros((n, len(TERM_NAMES)), np.float32), np.zeros(n, np.float32), np.zeros(n, np.bool_),
                   np.zeros(n, np.bool_), np.zeros(n, np.int8), np.zeros(n))


class Rays(NamedTuple):
    """The range rays, relative to the heading."""

    cos: np.ndarray
    """(n_rays,) float64: cosine of each ray's offset."""
    sin: np.ndarray
    """(n_rays,) float64: sine of each ray's offset."""
    front: np.ndarray
    """(n_rays,) bool: the ray looks forward (the front rays of R_safe)."""

    @classmethod
    def of(cls, cfg: WorldConfig) -> Rays:
        """The rays of a world configuration."""
        offsets = cfg.ray_offsets_rad
        return cls(np.cos(offsets), np.sin(offsets), cfg.front_ray_mask)


class DisturbanceState(NamedTuple):
    """The disturbances' state of N envs (used only by the disturbed kernels)."""

    rng: np.ndarray
    """(N,) uint64: each env's random stream (splitmix64)."""
    wind: np.ndarray
    """(N, 2) float64: the episode's constant wind, m/s."""
    gust: np.ndarray
    """(N, 2) float64: the current gust, m/s."""
    delay_buffer: np.ndarray
    """(N, max(1, delay steps), 2) float64: the commands in the actuation delay line."""
    applied: np.ndarray
    """(N, 2) float64: the command applied in the step, after the delay."""

    @classmethod
    def zeros(cls, n: int, delay_steps: int) -> DisturbanceState:
        return cls(np.zeros(n, np.uint64), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, max(1, delay_steps), 2)),
                   np.zeros((n, 2)))


_NO_HIT = 2.0  # "no contact within this step" for the contact parameter s in [0, 1]
_jit = nb.njit(cache=True, fastmath=False, nogil=True)


def pack_params(cfg: WorldConfig, arena_length_m: float, arena_width_m: float) -> np.ndarray:
    """The settings as the float vector the kernels read (indices P_*)."""
    p = np.zeros(P_SIZE)
    p[P_DT] = cfg.dt_s
    p[P_VMIN] = cfg.min_speed_mps
    p[P_VMAX] = cfg.max_speed_mps
    p[P_AMAX] = cfg.max_accel_mps2
    p[P_WMAX] = cfg.max_turn_rate_rad_s
    p[P_LATMAX] = cfg.max_overload_g * cfg.gravity_mps2
    p[P_RANGE] = cfg.detection_range_m
    p[P_MARGIN] = cfg.safety_margin_m
    p[P_ARRIVE] = cfg.arrival_radius_m
    p[P_MAXSTEPS] = cfg.max_steps
    p[P_WEIGHTS:P_WEIGHTS + len(TERM_NAMES)] = cfg.reward.weight_vector()  # by name, in TERM_NAMES order
    p[P_AVOID] = cfg.reward.avoid_bonus
    p[P_COLL] = cfg.reward.collision_penalty
    p[P_OOB] = cfg.reward.out_of_bounds_penalty
    p[P_ARRBONUS] = cfg.reward.arrival_bonus
    p[P_NOARR] = cfg.reward.no_arrival_penalty
    p[P_TIMEPEN] = cfg.reward.time_penalty_per_s
    p[P_ENGAGE] = cfg.reward.avoid_engage_range_m
    p[P_ARENA_X] = arena_length_m
    p[P_ARENA_Y] = arena_width_m
    p[P_SINCOS] = 1.0 if cfg.angles == "sincos" else 0.0
    layout = cfg.observation_layout()
    for index, part in ((P_O_TIME, "time"), (P_O_RAYS, "rays"), (P_O_BORDER, "border_rays"),
                        (P_O_VEL, "ray_velocities"), (P_O_CLOSE, "ray_closing_speed"), (P_O_TARGET, "target"),
                        (P_O_DIST, "target_distance"), (P_O_TRACK, "tracked_threats")):
        p[index] = layout[part].start if part in layout else -1.0
    p[P_TRACK_K] = cfg.tracked_threats
    p[P_ALIGNED] = 1.0 if cfg.reward.mode == "aligned" else 0.0
    p[P_TIMEOUT_FORFEITS] = 1.0 if cfg.reward.timeout_forfeits else 0.0
    p[P_MOTION_GAIN] = 1.0 if cfg.reward.motion_from_gain else 0.0
    return p


def pack_motion_params(cfg: WorldConfig, arena_length_m: float, arena_width_m: float) -> np.ndarray:
    """Parameters for stepping without sensing (the planner, the shield): the paper's observation
    with one ray and a detection range of zero, so the step skips the ray casts (they never affect
    motion, collision or arrival); its observation row needs ``MOTION_OBS_SIZE`` entries."""
    plain = dataclasses.replace(cfg, observation="paper", angles="scaled", border_rays=False,
                                ray_closing_speed=False, tracked_threats=0, n_rays=1)
    p = pack_params(plain, arena_length_m, arena_width_m)
    p[P_RANGE] = 1e-9
    return p


MOTION_OBS_SIZE = 9
"""Observation entries of ``pack_motion_params``'s world (the paper's with one ray)."""




# ---------------------------------------------------------------------------------------------
# Geometry primitives (also the functions the oracle tests check against shapely).


@_jit
def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    a = a + 2.0 * math.pi * math.floor((math.pi - a) / (2.0 * math.pi))
    # the floor can be off by one within an ulp of an odd multiple of pi
    if a > math.pi:
        a -= 2.0 * math.pi
    elif a <= -math.pi:
        a += 2.0 * math.pi
    return a


@_jit
def fold(x: float, u: float, size: float):
    """Reflect a coordinate x (moving at u) back into [0, size], however far it went: a triangle
    wave of period 2 size. Returns the folded coordinate and the velocity, its sign flipped when
    the number of reflections is odd."""
    if 0.0 <= x <= size:
        return x, u
    period = 2.0 * size
    m = x - period * math.floor(x / period)
    if m < 0.0:  # x a tiny negative number: x / period underflowed to -0 and floor took no period off
        m += period
    if m > size:
        return period - m, -u
    return m, u


@_jit
def segment_first_contact(px: float, py: float, dx: float, dy: float, radius: float) -> float:
    """First s in [0, 1] where p + s d comes strictly inside the circle |q| < radius at the origin.

    Returns 0 when p starts inside, and 2 (no contact) when the segment stays outside or only
    touches the circle. Moving circles reduce to this in the circle's frame.
    """
    c = px * px + py * py - radius * radius
    if c < 0.0:
        return 0.0
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    if a == 0.0 or b >= 0.0:
        return _NO_HIT
    disc = b * b - a * c
    if disc <= 0.0:
        return _NO_HIT
    s = (-b - math.sqrt(disc)) / a
    if s > 1.0:
        return _NO_HIT
    return s


@_jit
def segment_min_distance(px: float, py: float, dx: float, dy: float) -> float:
    """Smallest |p + s d| over s in [0, 1]: the closest approach of a segment to the origin."""
    a = dx * dx + dy * dy
    s = 0.0
    if a > 0.0:
        s = -(px * dx + py * dy) / a
        s = min(1.0, max(0.0, s))
    qx = px + s * dx
    qy = py + s * dy
    return math.sqrt(qx * qx + qy * qy)


@_jit
def ray_circle_distance(px: float, py: float, ux: float, uy: float,
                        cx: float, cy: float, radius: float, max_range: float) -> float:
    """Distance along the unit ray p + t u (t >= 0) to the edge of circle (c, radius), capped at
    max_range; 0 when p is inside the circle."""
    fx = px - cx
    fy = py - cy
    c = fx * fx + fy * fy - radius * radius
    if c <= 0.0:
        return 0.0
    b = fx * ux + fy * uy
    if b >= 0.0:
        return max_range
    disc = b * b - c
    if disc < 0.0:
        return max_range
    t = -b - math.sqrt(disc)
    return min(t, max_range)


@_jit
def ray_border_distance(px: float, py: float, ux: float, uy: float, length: float, width: float,
                        max_range: float) -> float:
    """Distance along the unit ray p + t u (t >= 0) to the border of the arena [0, length] x
    [0, width], capped at max_range; 0 when p lies outside the arena."""
    if px < 0.0 or px > length or py < 0.0 or py > width:
        return 0.0
    t = max_range
    if ux > 0.0:
        t = min(t, (length - px) / ux)
    elif ux < 0.0:
        t = min(t, -px / ux)
    if uy > 0.0:
        t = min(t, (width - py) / uy)
    elif uy < 0.0:
        t = min(t, -py / uy)
    return t


# ---------------------------------------------------------------------------------------------
# The polygon threats' part of a step, each a call taken only when env i has polygons: the arrays are
# taken out of the state inside the call, so a circle world's step pays nothing for them.


@nb.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _has_polygons(state, i) -> bool:
    """Whether env i has polygon threats: they fill their slots from the first, so an empty first
    slot means none (a circle world's step then skips every polygon call)."""
    return state.poly_bound[i, 0, 2] > 0.0


@_jit
def _polygon_rays(i, x, y, cb, sb, ray_cos, ray_sin, big_l, state, obs, col0, vel0, rich, close0,
                  speed_frac) -> None:
    layout_rays(i, x, y, cb, sb, ray_cos, ray_sin, big_l, state.poly_edges, state.poly_first, state.poly_bound,
                obs, col0, vel0, rich, close0, speed_frac)


@_jit
def _polygon_contact(i, x0, y0, dx, dy, state) -> float:
    return layout_first_contact(i, x0, y0, dx, dy, state.poly_edges, state.poly_first, state.poly_bound)


@_jit
def _polygon_clearance(i, x0, y0, dx, dy, state, below) -> float:
    return layout_clearance(i, x0, y0, dx, dy, state.poly_edges, state.poly_first, state.poly_bound, below)


@_jit
def _polygon_avoidance(i, x1, y1, state, engage, arrived) -> int:
    return layout_avoidance(i, x1, y1, state.poly_edges, state.poly_first, state.poly_bound, state.poly_engaged,
                            state.poly_avoided, engage, arrived)


# ---------------------------------------------------------------------------------------------
# Sensing and observation.


@_jit
def _border_rays(i, P, ray_cos, ray_sin, x, y, cb, sb, obs):
    """Env i's border rays (WorldConfig.border_rays): each ray's range to the arena border over L,
    from position (x, y) and heading (cos, sin) = (cb, sb)."""
    o = int(P[P_O_BORDER])
    big_l = P[P_RANGE]
    for r in range(ray_cos.shape[0]):
        ux = cb * ray_cos[r] - sb * ray_sin[r]
        uy = sb * ray_cos[r] + cb * ray_sin[r]
        obs[i, o + r] = ray_border_distance(x, y, ux, uy, P[P_ARENA_X], P[P_ARENA_Y], big_l) / big_l


@_jit
def _write_angle(i, P, obs, j, a):
    """Angle a at obs[i, j]: a / pi, or cos a and sin a at j, j + 1 (WorldConfig.angles)."""
    if P[P_SINCOS] > 0.5:
        obs[i, j] = math.cos(a)
        obs[i, j + 1] = math.sin(a)
    else:
        obs[i, j] = a / math.pi


@_jit
def _tracked_threats(i, P, state, obs, x, y, cb, sb):
    """The tracker's picture (``WorldConfig.tracked_threats``): the P[P_TRACK_K] nearest circular
    threats by edge distance (ties: the lower slot first) among those whose edge lies within the
    detection range, TRACKED_THREAT_FEATURES (7) entries each from P[P_O_TRACK] on, the empty slots
    zero."""
    threat_pos, threat_vel, threat_radius = state.threat_pos, state.threat_vel, state.threat_radius
    big_l = P[P_RANGE]
    vmax = P[P_VMAX]
    j = int(P[P_O_TRACK])
    prev_e = -math.inf
    prev_k = -1
    for _slot in range(int(P[P_TRACK_K])):
        best_k = -1
        best_e = math.inf
        for k in range(threat_radius.shape[1]):
            rad = threat_radius[i, k]
            if rad <= 0.0:
                continue
            e = math.hypot(threat_pos[i, k, 0] - x, threat_pos[i, k, 1] - y) - rad
            if e >= big_l or e < prev_e or (e == prev_e and k <= prev_k):
                continue  # beyond range, or already listed
            if e < best_e:
                best_e = e
                best_k = k
        if best_k < 0:
            for f in range(TRACKED_THREAT_FEATURES):
                obs[i, j + f] = 0.0
        else:
            prev_e = best_e
            prev_k = best_k
            dx = threat_pos[i, best_k, 0] - x
            dy = threat_pos[i, best_k, 1] - y
            d = math.hypot(dx, dy)
            rad = threat_radius[i, best_k]
            wx = threat_vel[i, best_k, 0]
            wy = threat_vel[i, best_k, 1]
            obs[i, j] = max(best_e, -big_l) / big_l
            obs[i, j + 1] = (dx * cb + dy * sb) / d if d > 0.0 else 1.0
            obs[i, j + 2] = (-dx * sb + dy * cb) / d if d > 0.0 else 0.0
            obs[i, j + 3] = rad / (rad + big_l)
            obs[i, j + 4] = (wx * cb + wy * sb) / vmax
            obs[i, j + 5] = (-wx * sb + wy * cb) / vmax
            obs[i, j + 6] = 1.0
        j += TRACKED_THREAT_FEATURES


@nb.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _observe_one(i, P, rays, state, obs) -> float:
    """Write env i's observation row and return R_safe (section 4.1 and 4.3).

    paper: [x/X, y/Y, v/Vmax, beta/pi, t/T | l_1/L .. l_n/L | xt/X, yt/Y, phi/pi]
    The options (WorldConfig; the parts start at P[P_O_*], docs/environment.md): sin/cos angles;
    border rays after the threat rays; rich: n ray-hit threat velocities (body frame, /Vmax), and
    the target distance / arena diagonal at the end; per-ray closing speeds; the tracked threats
    (``_tracked_threats``) last.
    rays: cosine and sine of each ray's offset from the heading, and which rays look forward.
    """
    ray_cos, ray_sin, front_mask = rays
    pos, speed, heading, steps, target = state.pos, state.speed, state.heading, state.steps, state.target
    threat_pos, threat_vel, threat_radius = state.threat_pos, state.threat_vel, state.threat_radius
    n_rays = ray_cos.shape[0]
    big_l = P[P_RANGE]
    ax = P[P_ARENA_X]
    ay = P[P_ARENA_Y]
    o_rays = int(P[P_O_RAYS])
    o_vel = int(P[P_O_VEL])
    o_close = int(P[P_O_CLOSE])
    x = pos[i, 0]
    y = pos[i, 1]
    b = heading[i]
    tx = target[i, 0]
    ty = target[i, 1]
    obs[i, 0] = x / ax
    obs[i, 1] = y / ay
    obs[i, 2] = speed[i] / P[P_VMAX]
    _write_angle(i, P, obs, 3, b)
    obs[i, int(P[P_O_TIME])] = steps[i] / P[P_MAXSTEPS]
    rich = o_vel >= 0
    closing = o_close >= 0
    cb = math.cos(b)
    sb = math.sin(b)
    for r in range(n_rays):
        obs[i, o_rays + r] = big_l
        if rich:
            obs[i, o_vel + 2 * r] = 0.0
            obs[i, o_vel + 2 * r + 1] = 0.0
        if closing:
            obs[i, o_close + r] = 0.0
    # Ray ranges: the rays' slots hold raw distances in metres until normalised below. A threat
    # whose edge lies beyond the range cannot be seen by any ray and is skipped.
    for k in range(threat_radius.shape[1]):
        rad = threat_radius[i, k]
        if rad <= 0.0:
            continue
        cx = threat_pos[i, k, 0]
        cy = threat_pos[i, k, 1]
        if math.hypot(x - cx, y - cy) - rad >= big_l:
            continue
        for r in range(n_rays):
            ux = cb * ray_cos[r] - sb * ray_sin[r]
            uy = sb * ray_cos[r] + cb * ray_sin[r]
            d = ray_circle_distance(x, y, ux, uy, cx, cy, rad, big_l)
            if d < obs[i, o_rays + r]:
                obs[i, o_rays + r] = d
                wx = threat_vel[i, k, 0]
                wy = threat_vel[i, k, 1]
                if rich:
                    obs[i, o_vel + 2 * r] = (wx * cb + wy * sb) / P[P_VMAX]
                    obs[i, o_vel + 2 * r + 1] = (-wx * sb + wy * cb) / P[P_VMAX]
                if closing:  # (UAV velocity - threat velocity) along the ray
                    obs[i, o_close + r] = ((speed[i] * cb - wx) * ux + (speed[i] * sb - wy) * uy) / P[P_VMAX]
    if _has_polygons(state, i):
        _polygon_rays(i, x, y, cb, sb, ray_cos, ray_sin, big_l, state, obs, o_rays, o_vel, rich, o_close,
                      speed[i] / P[P_VMAX])
    front_sum = 0.0
    n_front = 0
    rear_min = big_l
    n_rear = 0
    for r in range(n_rays):
        d = obs[i, o_rays + r]
        obs[i, o_rays + r] = d / big_l
        if front_mask[r]:
            front_sum += d
            n_front += 1
        else:
            rear_min = min(rear_min, d)
            n_rear += 1
    if P[P_O_BORDER] >= 0.0:
        _border_rays(i, P, ray_cos, ray_sin, x, y, cb, sb, obs)
    j = int(P[P_O_TARGET])
    obs[i, j] = tx / ax
    obs[i, j + 1] = ty / ay
    _write_angle(i, P, obs, j + 2, wrap_angle(math.atan2(ty - y, tx - x) - b))
    if P[P_O_DIST] >= 0.0:
        obs[i, int(P[P_O_DIST])] = math.hypot(tx - x, ty - y) / math.hypot(ax, ay)
    if P[P_O_TRACK] >= 0.0:
        _tracked_threats(i, P, state, obs, x, y, cb, sb)
    # R_safe: (sum of front ranges + min of rear ranges) / ((n_front + 1) L), in [0, 1]; positive
    # when nothing is detected, shifted to [-1, 0) as soon as any ray sees a threat. The aligned
    # reward shifts it always (continuous: 0 when nothing is detected).
    if n_rear > 0:
        frac = (front_sum + rear_min) / ((n_front + 1) * big_l)
    else:
        frac = front_sum / (n_front * big_l)
    return frac if (frac >= 1.0 and P[P_ALIGNED] < 0.5) else frac - 1.0


@_jit
def _start_one(i, P, rays, state, obs):
    """After a reset of env i: clear the avoidance bookkeeping and write the first observation.
    A threat whose edge is already within the engage range at the start never pays R_p: the UAV
    did not fly up to it (it is marked avoided without a reward)."""
    pos, threat_pos, threat_radius = state.pos, state.threat_pos, state.threat_radius
    engaged, avoided = state.engaged, state.avoided
    for k in range(threat_radius.shape[1]):
        rad = threat_radius[i, k]
        edge = math.hypot(pos[i, 0] - threat_pos[i, k, 0], pos[i, 1] - threat_pos[i, k, 1]) - rad
        engaged[i, k] = False
        avoided[i, k] = rad > 0.0 and edge < P[P_ENGAGE]
    if _has_polygons(state, i):
        layout_start(i, pos[i, 0], pos[i, 1], state.poly_edges, state.poly_first, state.poly_bound,
                     state.poly_engaged, state.poly_avoided, P[P_ENGAGE])
    _observe_one(i, P, rays, state, obs)


# ---------------------------------------------------------------------------------------------
# The step.


@_jit
def _bonuses_paid(i, threat_radius, engaged, avoided) -> int:
    """How many avoidance bonuses env i's episode has paid: threats engaged and then avoided (those
    within the engage range at the start are marked avoided without ever being engaged)."""
    paid = 0
    for k in range(threat_radius.shape[1]):
        if threat_radius[i, k] > 0.0 and engaged[i, k] and avoided[i, k]:
            paid += 1
    return paid


@_jit
def step_one(i, actions, P, rays, state, out):
    """One step of dt for env i of the batch ``state`` (a ``WorldState``) in still air, with the
    command ``actions[i]`` in [-1, 1]^2: moves env i (and its threats) in place and writes row i of
    every output (a ``StepOutputs``). ``P`` is ``pack_params``'s vector, ``rays`` the ``Rays``.
    The envs' batch kernels and the planner's motions both fly this function."""
    _step_flown(i, actions, 0.0, 0.0, P, rays, state, out)


@nb.njit(cache=True, fastmath=False, nogil=True, inline="always")  # inlined: the still step pays no call
def _step_flown(i, actions, wind_x, wind_y, P, rays, state, out):
    """One step of dt for env i with the wind (wind_x, wind_y) m/s carrying it over ground."""
    pos, speed, heading, steps, target = state.pos, state.speed, state.heading, state.steps, state.target
    threat_pos, threat_vel, threat_radius = state.threat_pos, state.threat_vel, state.threat_radius
    engaged, avoided = state.engaged, state.avoided
    obs, reward, terms, cost = out.obs, out.reward, out.terms, out.cost
    terminated, truncated, event, clearance = out.terminated, out.truncated, out.event, out.clearance
    dt = P[P_DT]
    ax = P[P_ARENA_X]
    ay = P[P_ARENA_Y]
    # Action in [-1, 1]^2 scaled to (a, omega); omega also capped by the overload v*omega <= n g.
    a = min(1.0, max(-1.0, actions[i, 0])) * P[P_AMAX]
    w = min(1.0, max(-1.0, actions[i, 1])) * P[P_WMAX]
    v = speed[i]
    b = heading[i]
    w_lim = P[P_LATMAX] / max(v, 1e-9)
    w = min(w_lim, max(-w_lim, w))
    # Eq. (4): position from the previous speed and heading, then speed and heading.
    x0 = pos[i, 0]
    y0 = pos[i, 1]
    dx = v * dt * math.cos(b)
    dy = v * dt * math.sin(b)
    if wind_x != 0.0 or wind_y != 0.0:
        dx += wind_x * dt
        dy += wind_y * dt
    v1 = min(P[P_VMAX], max(P[P_VMIN], v + a * dt))
    b1 = wrap_angle(b + w * dt)

    # First contact along the step: with a threat (swept, in each threat's frame), with the arrival
    # circle, with the arena border. The earliest ends the episode (a tie counts as a collision).
    n_threats = threat_radius.shape[1]
    s_hit = _NO_HIT
    for k in range(n_threats):
        rad = threat_radius[i, k]
        if rad > 0.0:
            s = segment_first_contact(x0 - threat_pos[i, k, 0], y0 - threat_pos[i, k, 1],
                                      dx - threat_vel[i, k, 0] * dt, dy - threat_vel[i, k, 1] * dt, rad)
            s_hit = min(s_hit, s)
    polygons = _has_polygons(state, i)
    if polygons:
        s_hit = min(s_hit, _polygon_contact(i, x0, y0, dx, dy, state))
    tx = target[i, 0]
    ty = target[i, 1]
    s_arr = segment_first_contact(x0 - tx, y0 - ty, dx, dy, P[P_ARRIVE])
    x1 = x0 + dx
    y1 = y0 + dy
    s_out = _NO_HIT
    if x1 < 0.0:
        s_out = min(s_out, x0 / (x0 - x1))
    elif x1 > ax:
        s_out = min(s_out, (ax - x0) / (x1 - x0))
    if y1 < 0.0:
        s_out = min(s_out, y0 / (y0 - y1))
    elif y1 > ay:
        s_out = min(s_out, (ay - y0) / (y1 - y0))

    ev = EV_NONE
    s_end = 1.0
    if s_hit <= 1.0 and s_hit <= s_arr and s_hit <= s_out:
        ev = EV_COLLISION
        s_end = s_hit
    elif s_arr <= 1.0 and s_arr <= s_out:
        ev = EV_ARRIVAL
        s_end = s_arr
    elif s_out <= 1.0:
        ev = EV_OUT_OF_BOUNDS  # the UAV is out: keep the full step so the position shows it

    # Closest approach over the part of the step actually flown (the cost), then move the threats
    # over the whole step, folding their path back into the arena at the border (a reflection).
    min_clear = np.inf
    for k in range(n_threats):
        rad = threat_radius[i, k]
        if rad <= 0.0:
            continue
        ux = threat_vel[i, k, 0]
        uy = threat_vel[i, k, 1]
        min_clear = min(min_clear, segment_min_distance(
            x0 - threat_pos[i, k, 0], y0 - threat_pos[i, k, 1],
            s_end * (dx - ux * dt), s_end * (dy - uy * dt)) - rad)
        if ux != 0.0 or uy != 0.0:
            threat_pos[i, k, 0], threat_vel[i, k, 0] = fold(threat_pos[i, k, 0] + ux * dt, ux, ax)
            threat_pos[i, k, 1], threat_vel[i, k, 1] = fold(threat_pos[i, k, 1] + uy * dt, uy, ay)
    if polygons:
        min_clear = _polygon_clearance(i, x0, y0, s_end * dx, s_end * dy, state, min_clear)

    x1 = x0 + s_end * dx
    y1 = y0 + s_end * dy
    pos[i, 0] = x1
    pos[i, 1] = y1
    speed[i] = v1
    heading[i] = b1
    steps[i] += 1
    if ev == EV_NONE and steps[i] >= P[P_MAXSTEPS]:
        ev = EV_TIMEOUT

    r_safe = _observe_one(i, P, rays, state, obs)

    # Reward terms of section 4.3 (unweighted).
    d0 = math.hypot(x0 - tx, y0 - ty)
    d1 = math.hypot(x1 - tx, y1 - ty)
    r_app = d0 - d1
    if P[P_MOTION_GAIN] > 0.5:  # the speed gained toward the target over the step: circling pays nothing
        r_mot = r_app / P[P_DT]
    else:  # the paper's v cos(phi), the heading after the step's turn
        r_mot = v1 * math.cos(wrap_angle(math.atan2(ty - y1, tx - x1) - b1))
    r_p = 0.0
    aligned = P[P_ALIGNED] > 0.5
    if ev == EV_COLLISION or ev == EV_OUT_OF_BOUNDS:
        r_p = P[P_COLL] if ev == EV_COLLISION else P[P_OOB]
        if aligned:
            r_p -= P[P_AVOID] * _bonuses_paid(i, threat_radius, engaged, avoided)
    else:
        engage = P[P_ENGAGE]
        for k in range(n_threats):
            if threat_radius[i, k] <= 0.0 or avoided[i, k]:
                continue
            edge = math.hypot(x1 - threat_pos[i, k, 0], y1 - threat_pos[i, k, 1]) - threat_radius[i, k]
            # The aligned reward engages only a threat that stands in the way: within R + d_safe
            # of the straight line from the UAV to the target.
            if edge < engage and (not aligned or engaged[i, k] or segment_min_distance(
                    x1 - threat_pos[i, k, 0], y1 - threat_pos[i, k, 1], tx - x1, ty - y1)
                    < threat_radius[i, k] + P[P_MARGIN]):
                engaged[i, k] = True
            # An engaged threat is avoided when left behind beyond the engage range, or on arrival.
            if engaged[i, k] and (edge >= engage or ev == EV_ARRIVAL):
                avoided[i, k] = True
                r_p += P[P_AVOID]
        if polygons:
            left_behind = _polygon_avoidance(i, x1, y1, state, engage, ev == EV_ARRIVAL)
            if left_behind > 0:
                r_p += P[P_AVOID] * left_behind
        if ev == EV_TIMEOUT and P[P_TIMEOUT_FORFEITS] > 0.5:  # this step's bonuses included
            r_p -= P[P_AVOID] * _bonuses_paid(i, threat_radius, engaged, avoided)
    if ev == EV_ARRIVAL:
        r_s = P[P_ARRBONUS]
    elif ev != EV_NONE:
        r_s = P[P_NOARR]
    else:
        r_s = -P[P_TIMEPEN] * steps[i] * dt

    terms[i, T_APPROACH] = r_app
    terms[i, T_SAFETY] = r_safe
    terms[i, T_MOTION] = r_mot
    terms[i, T_THREATS] = r_p
    terms[i, T_OUTCOME] = r_s
    # The named sum: weight[name] x term[name] over the terms (in TERM_NAMES order).
    reward[i] = (P[P_WEIGHTS + T_APPROACH] * r_app + P[P_WEIGHTS + T_SAFETY] * r_safe
                 + P[P_WEIGHTS + T_MOTION] * r_mot + P[P_WEIGHTS + T_THREATS] * r_p
                 + P[P_WEIGHTS + T_OUTCOME] * r_s)
    cost[i] = 1.0 if (min_clear < P[P_MARGIN] or ev == EV_OUT_OF_BOUNDS) else 0.0
    clearance[i] = min_clear
    event[i] = ev
    terminated[i] = ev == EV_ARRIVAL or ev == EV_COLLISION or ev == EV_OUT_OF_BOUNDS
    truncated[i] = ev == EV_TIMEOUT


# The batch kernels, each twice: spread over all cores for large batches, and on one core for small
# ones, where waking the worker threads costs more than it saves. (Two functions, not one compiled
# twice: numba's on-disk cache would hand one variant's machine code to the other.)
#
# They take the tuples' arrays flat, ``kernel(..., *rays, *state, *out)``, and rebuild the tuples
# inside: numba's dispatcher types a flat array in C but a NamedTuple in Python, which doubled the
# call overhead of a batch-of-one step (5 -> 10 us). The per-env functions are called, not inlined,
# in the prange loops: numba (0.68) loses the writes that code inlined into a prange body makes
# through the fields of a NamedTuple (tests/test_world_terms.py checks the batch against single envs).
PARALLEL_MIN_BATCH = 64
"""Batches from this size use the multi-core kernels."""

# numba slices a tuple by literal bounds only, so the kernels below spell them: 3 arrays of the rays,
# then 15 of the state, then 8 outputs (or the observation alone), then the disturbances'. A field
# added to one of the tuples moves these bounds.
assert (len(Rays._fields), len(WorldState._fields), len(StepOutputs._fields)) == (3, 15, 8), \
    "a tuple of the world gained a field: update the literal slice bounds of the batch kernels"


def kernel_arrays(*tuples) -> tuple:
    """The arrays of ``tuples`` (``Rays``, ``WorldState``, then ``StepOutputs`` or the observation, then
    ``DisturbanceState``) as the flat argument list of a batch kernel."""
    flat: list = []
    for t in tuples:
        if isinstance(t, tuple):
            flat.extend(t)
        else:
            flat.append(t)
    return tuple(flat)


@nb.njit(cache=True, parallel=True)
def observe_kernel(idx, P, *arrays):
    """Start the episodes of the envs in idx (see ``_start_one``), on all cores; ``arrays``:
    ``kernel_arrays(rays, state, obs)``."""
    rays, state, obs = Rays(*arrays[:3]), WorldState(*arrays[3:18]), arrays[18]
    for j in nb.prange(idx.shape[0]):
        _start_one(idx[j], P, rays, state, obs)


@nb.njit(cache=True)
def observe_kernel_serial(idx, P, *arrays):
    """``observe_kernel`` on one core."""
    rays, state, obs = Rays(*arrays[:3]), WorldState(*arrays[3:18]), arrays[18]
    for j in range(idx.shape[0]):
        _start_one(idx[j], P, rays, state, obs)


@nb.njit(cache=True, parallel=True)
def step_kernel(active, actions, P, *arrays):
    """Advance every env i with active[i] by one step of dt (``step_one``), writing all outputs in
    place, on all cores; ``arrays``: ``kernel_arrays(rays, state, out)``. Inactive envs keep their
    state; their outputs are left for the caller to fill."""
    rays, state, out = Rays(*arrays[:3]), WorldState(*arrays[3:18]), StepOutputs(*arrays[18:])
    for i in nb.prange(active.shape[0]):
        if active[i]:
            step_one(i, actions, P, rays, state, out)


@nb.njit(cache=True)
def step_kernel_serial(active, actions, P, *arrays):
    """``step_kernel`` on one core."""
    rays, state, out = Rays(*arrays[:3]), WorldState(*arrays[3:18]), StepOutputs(*arrays[18:])
    for i in range(active.shape[0]):
        if active[i]:
            step_one(i, actions, P, rays, state, out)


# ---------------------------------------------------------------------------------------------
# Disturbances (WorldConfig.disturbances, docs/robustness.md). Separate kernels, used only when a
# disturbance is on, so the still world runs the code above unchanged. Each env draws from its own
# random stream (splitmix64 on one uint64 of state), so the draws do not depend on how the batch
# is spread over threads, and do not touch the layout streams: a seed gives the same scenarios at
# every disturbance level.

(D_WIND, D_WIND_DIR, D_GUST_STD, D_GUST_TAU, D_RAY_NOISE, D_RAY_DROP, D_RAY_QUANT, D_POS_NOISE,
 D_HEAD_NOISE, D_DELAY, D_THREAT_SPEED, D_THREAT_HEADING, D_GUST_DECAY, D_GUST_KICK, D_SIZE) = range(15)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


def pack_disturbances(cfg: WorldConfig) -> np.ndarray:
    """The disturbance settings as the float vector the disturbed kernels read (indices D_*);
    angles in radians, an unset wind direction as NaN (drawn per episode)."""
    d = cfg.disturbances
    p = np.zeros(D_SIZE)
    p[D_WIND] = d.wind_mps
    p[D_WIND_DIR] = math.nan if d.wind_direction_deg is None else math.radians(d.wind_direction_deg)
    p[D_GUST_STD] = d.gust_std_mps
    p[D_GUST_TAU] = d.gust_time_constant_s
    p[D_RAY_NOISE] = d.ray_noise_frac
    p[D_RAY_DROP] = d.ray_dropout_prob
    p[D_RAY_QUANT] = d.ray_quantum_m
    p[D_POS_NOISE] = d.position_noise_m
    p[D_HEAD_NOISE] = math.radians(d.heading_noise_deg)
    p[D_DELAY] = d.action_delay_steps
    p[D_THREAT_SPEED] = d.threat_speed_jitter_frac
    p[D_THREAT_HEADING] = math.radians(d.threat_heading_jitter_deg)
    if d.gust_std_mps > 0.0:  # the gusts' exact Ornstein-Uhlenbeck step over dt, worked out once
        p[D_GUST_DECAY] = math.exp(-cfg.dt_s / d.gust_time_constant_s)
        p[D_GUST_KICK] = d.gust_std_mps * math.sqrt(1.0 - p[D_GUST_DECAY] ** 2)
    return p


@_jit
def _uniform(rng, i) -> float:
    """Next draw in [0, 1) of env i's stream (splitmix64, Steele et al. 2014)."""
    z = rng[i] + _GOLDEN
    rng[i] = z
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return (z >> _S11) * (1.0 / 9007199254740992.0)


@_jit
def _normal(rng, i) -> float:
    """A standard normal draw of env i's stream (Box-Muller, one of its two normals)."""
    u = 1.0 - _uniform(rng, i)  # in (0, 1]
    return math.sqrt(-2.0 * math.log(u)) * math.cos(2.0 * math.pi * _uniform(rng, i))


@_jit
def _normal_pair(rng, i):
    """Two independent standard normal draws of env i's stream (Box-Muller, both normals)."""
    u = 1.0 - _uniform(rng, i)  # in (0, 1]
    rho = math.sqrt(-2.0 * math.log(u))
    theta = 2.0 * math.pi * _uniform(rng, i)
    return rho * math.cos(theta), rho * math.sin(theta)


@nb.njit(cache=True, fastmath=False, nogil=True, inline="always")  # inlined: see _step_disturbed_one
def _disturb_observation(i, P, D, rng, rays, state, obs):
    """Sensor disturbances on env i's fresh observation row: range noise, quantisation and
    dropout of the rays, noise on the observed position and heading. A ray that sees nothing
    reads full range whatever it draws, so it draws nothing."""
    ray_cos, ray_sin = rays.cos, rays.sin
    pos, heading, target = state.pos, state.heading, state.target
    n_rays = ray_cos.shape[0]
    big_l = P[P_RANGE]
    o_rays = int(P[P_O_RAYS])
    o_vel = int(P[P_O_VEL])
    o_close = int(P[P_O_CLOSE])
    noise, drop, quantum = D[D_RAY_NOISE], D[D_RAY_DROP], D[D_RAY_QUANT]
    if noise > 0.0 or drop > 0.0 or quantum > 0.0:
        for r in range(n_rays):
            f = obs[i, o_rays + r]
            if f >= 1.0:
                continue  # nothing seen (its velocity slots, if any, are already zero)
            lost = drop > 0.0 and _uniform(rng, i) < drop
            if not lost:
                d = f * big_l
                if noise > 0.0:
                    d = max(0.0, d + noise * d * _normal(rng, i))
                if quantum > 0.0:
                    d = quantum * math.floor(d / quantum + 0.5)
                f = min(d, big_l) / big_l
                lost = f >= 1.0
            if lost:
                f = 1.0
                if o_vel >= 0:
                    obs[i, o_vel + 2 * r] = 0.0
                    obs[i, o_vel + 2 * r + 1] = 0.0
                if o_close >= 0:
                    obs[i, o_close + r] = 0.0
            obs[i, o_rays + r] = f
    if D[D_POS_NOISE] > 0.0 or D[D_HEAD_NOISE] > 0.0:
        ax = P[P_ARENA_X]
        ay = P[P_ARENA_Y]
        nx, ny = _normal_pair(rng, i)
        x = pos[i, 0] + D[D_POS_NOISE] * nx
        y = pos[i, 1] + D[D_POS_NOISE] * ny
        b = wrap_angle(heading[i] + D[D_HEAD_NOISE] * _normal(rng, i))
        tx = target[i, 0]
        ty = target[i, 1]
        obs[i, 0] = x / ax
        obs[i, 1] = y / ay
        _write_angle(i, P, obs, 3, b)
        j = int(P[P_O_TARGET])
        _write_angle(i, P, obs, j + 2, wrap_angle(math.atan2(ty - y, tx - x) - b))
        if P[P_O_DIST] >= 0.0:
            obs[i, int(P[P_O_DIST])] = math.hypot(tx - x, ty - y) / math.hypot(ax, ay)
        if P[P_O_BORDER] >= 0.0:  # the geofence as seen from where the UAV believes it is
            _border_rays(i, P, ray_cos, ray_sin, x, y, math.cos(b), math.sin(b), obs)


@_jit  # called, not inlined, by the batch kernels (see PARALLEL_MIN_BATCH)
def _start_disturbed_one(i, P, D, rays, state, obs, dist):
    """``_start_one`` with the episode's disturbances drawn first: the wind, the gusts' first
    value (from their stationary distribution), an empty delay line, the threats' speeds and
    headings; the first observation is disturbed like every later one."""
    rng, wind, gust, delay_buffer = dist.rng, dist.wind, dist.gust, dist.delay_buffer
    threat_vel, threat_radius = state.threat_vel, state.threat_radius
    direction = D[D_WIND_DIR]
    if D[D_WIND] > 0.0:
        if math.isnan(direction):
            direction = 2.0 * math.pi * _uniform(rng, i)
        wind[i, 0] = D[D_WIND] * math.cos(direction)
        wind[i, 1] = D[D_WIND] * math.sin(direction)
    else:
        wind[i, 0] = 0.0
        wind[i, 1] = 0.0
    if D[D_GUST_STD] > 0.0:
        gx, gy = _normal_pair(rng, i)
        gust[i, 0] = D[D_GUST_STD] * gx
        gust[i, 1] = D[D_GUST_STD] * gy
    else:
        gust[i, 0] = 0.0
        gust[i, 1] = 0.0
    delay_buffer[i, :, :] = 0.0
    if D[D_THREAT_SPEED] > 0.0 or D[D_THREAT_HEADING] > 0.0:
        for k in range(threat_radius.shape[1]):
            ux = threat_vel[i, k, 0]
            uy = threat_vel[i, k, 1]
            if threat_radius[i, k] <= 0.0 or (ux == 0.0 and uy == 0.0):
                continue
            scale = 1.0 + D[D_THREAT_SPEED] * (2.0 * _uniform(rng, i) - 1.0)
            turn = D[D_THREAT_HEADING] * (2.0 * _uniform(rng, i) - 1.0)
            c = math.cos(turn)
            s = math.sin(turn)
            threat_vel[i, k, 0] = scale * (c * ux - s * uy)
            threat_vel[i, k, 1] = scale * (s * ux + c * uy)
    _start_one(i, P, rays, state, obs)
    _disturb_observation(i, P, D, rng, rays, state, obs)


@nb.njit(cache=True, fastmath=False, nogil=True, inline="always")  # inlined into _step_disturbed_envs
def _step_disturbed_one(i, actions, P, D, rays, state, out, dist):
    """``step_one`` with the actuation delay, the wind and its gusts, and the sensor disturbances."""
    rng, wind, gust, delay_buffer, applied = dist.rng, dist.wind, dist.gust, dist.delay_buffer, dist.applied
    steps = state.steps
    delay = int(D[D_DELAY])
    if delay > 0:
        slot = steps[i] % delay  # holds the command given `delay` steps ago (zero at first)
        applied[i, 0] = delay_buffer[i, slot, 0]
        applied[i, 1] = delay_buffer[i, slot, 1]
        delay_buffer[i, slot, 0] = actions[i, 0]
        delay_buffer[i, slot, 1] = actions[i, 1]
    else:
        applied[i, 0] = actions[i, 0]
        applied[i, 1] = actions[i, 1]
    if D[D_GUST_STD] > 0.0:
        # Exact discretisation of the Ornstein-Uhlenbeck process over dt (pack_disturbances).
        decay = D[D_GUST_DECAY]
        kick = D[D_GUST_KICK]
        gx, gy = _normal_pair(rng, i)
        gust[i, 0] = decay * gust[i, 0] + kick * gx
        gust[i, 1] = decay * gust[i, 1] + kick * gy
    _step_flown(i, applied, wind[i, 0] + gust[i, 0], wind[i, 1] + gust[i, 1], P, rays, state, out)
    _disturb_observation(i, P, D, rng, rays, state, out.obs)


@nb.njit(cache=True, parallel=True)
def observe_disturbed_kernel(idx, P, D, *arrays):
    """``observe_kernel`` with disturbances (``_start_disturbed_one``), on all cores; ``arrays``:
    ``kernel_arrays(rays, state, obs, dist)``."""
    rays, state, obs = Rays(*arrays[:3]), WorldState(*arrays[3:18]), arrays[18]
    dist = DisturbanceState(*arrays[19:])
    for j in nb.prange(idx.shape[0]):
        _start_disturbed_one(idx[j], P, D, rays, state, obs, dist)


@nb.njit(cache=True)
def observe_disturbed_kernel_serial(idx, P, D, *arrays):
    """``observe_disturbed_kernel`` on one core."""
    rays, state, obs = Rays(*arrays[:3]), WorldState(*arrays[3:18]), arrays[18]
    dist = DisturbanceState(*arrays[19:])
    for j in range(idx.shape[0]):
        _start_disturbed_one(idx[j], P, D, rays, state, obs, dist)


_CHUNK = 16
"""Envs per call of ``_step_disturbed_envs`` in the multi-core disturbed step."""


@_jit
def _step_disturbed_envs(lo, hi, active, actions, P, D, rays, state, out, dist):
    """``_step_disturbed_one`` for the active envs lo..hi-1. The step is inlined here and this loop
    is called from the batch kernels, once per chunk of envs: a call per env cost a quarter of the
    disturbed throughput, and inlining into the prange body loses writes (see PARALLEL_MIN_BATCH)."""
    for i in range(lo, hi):
        if active[i]:
            _step_disturbed_one(i, actions, P, D, rays, state, out, dist)


@nb.njit(cache=True, parallel=True)
def step_disturbed_kernel(active, actions, P, D, *arrays):
    """``step_kernel`` with disturbances (``_step_disturbed_one``), on all cores, in chunks of
    ``_CHUNK`` envs; ``arrays``: ``kernel_arrays(rays, state, out, dist)``."""
    rays, state = Rays(*arrays[:3]), WorldState(*arrays[3:18])
    out, dist = StepOutputs(*arrays[18:26]), DisturbanceState(*arrays[26:])
    n = active.shape[0]
    for c in nb.prange((n + _CHUNK - 1) // _CHUNK):
        _step_disturbed_envs(c * _CHUNK, min(n, (c + 1) * _CHUNK), active, actions, P, D, rays, state, out, dist)


@nb.njit(cache=True)
def step_disturbed_kernel_serial(active, actions, P, D, *arrays):
    """``step_disturbed_kernel`` on one core."""
    rays, state = Rays(*arrays[:3]), WorldState(*arrays[3:18])
    out, dist = StepOutputs(*arrays[18:26]), DisturbanceState(*arrays[26:])
    _step_disturbed_envs(0, active.shape[0], active, actions, P, D, rays, state, out, dist)
