"""The world's reward terms, events, cost and bookkeeping on hand-built maps (docs/environment.md).

Every expected number below is computed by hand from the formulas of docs/environment.md (eq. 4,
the reward table, the event table), never read back from the simulator. Unless a test says
otherwise the arena is the default 1000 m x 600 m, the arrival radius 20 m, d_safe 10 m, L = 200 m
and dt = 1 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point

import hppo_uav
from hppo_uav import ManeuverEnv, ManeuverVectorEnv, Threat, WorldConfig
from hppo_uav.errors import UserError
from hppo_uav.world import physics
from hppo_uav.world.physics import EVENT_NAMES, TERM_NAMES
from hppo_uav.world.scenario import Arena, FixedMap

L = 200.0  # detection range
G_LAT = 0.6 * 9.81  # n_max g, the overload limit on v * omega
ENGAGE = {"avoid_engage_range_m": 50.0}  # the warning band of R_p, given explicitly
F32 = {"rel": 1e-5, "abs": 1e-5}  # info terms are float32


def fmap(start, target, heading_deg=0.0, speed=10.0, static=(), moving=(), arena=None) -> FixedMap:
    kw = {} if arena is None else {"arena": arena}
    return FixedMap(start_xy_m=tuple(map(float, start)), target_xy_m=tuple(map(float, target)),
                    heading_deg=float(heading_deg), speed_mps=float(speed),
                    static_threats=tuple(Threat(*map(float, t)) for t in static),
                    moving_threats=tuple(Threat(*map(float, t)) for t in moving), name="terms-map", **kw)


def one_step(m: FixedMap, action=(0.0, 0.0), **overrides):
    env = ManeuverEnv(m, **overrides)
    env.reset(seed=0)
    return env, env.step(np.asarray(action, dtype=np.float64))


def fly(env: ManeuverEnv, n: int, action=(0.0, 0.0)):
    """Step n times with a constant action (stops early at an episode end); return the infos."""
    infos = []
    for _ in range(n):
        _, _, term, trunc, info = env.step(np.asarray(action, dtype=np.float64))
        infos.append(info)
        if term or trunc:
            break
    return infos


def wrap(a: float) -> float:
    """(-pi, pi], written independently of the kernel."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


# ---------------------------------------------------------------------------------------------
# 1. Reward terms.


def test_r_app_r_mot_r_s_follow_eq4_step_by_step():
    """Hand-integrated eq. (4): the position moves with the previous speed and heading, then the
    speed and heading change; R_app = d(t-1) - d(t), R_mot = v_new cos(phi_new), R_s = -0.001 t,
    R_safe = +1 with no threat at all, R_p = 0."""
    target = (400.0, 500.0)
    env = ManeuverEnv(fmap((100.0, 100.0), target, heading_deg=0.0, speed=10.0))
    env.reset(seed=0)
    # (a_cmd, omega_cmd): accelerate and turn left; full left turn at 15 m/s (overload cap
    # 5.886 / 15 = 0.3924 < 0.5 rad/s); brake hard while turning right (cap from the speed at
    # the start of the step, 15 m/s); full right turn at 5 m/s (cap 1.18 > 0.5: omega_max applies).
    plan = [(0.5, 0.4), (0.0, 1.0), (-1.0, -1.0), (0.0, -1.0)]
    x, y, v, b = 100.0, 100.0, 10.0, 0.0
    tx, ty = target
    for t, (a_cmd, w_cmd) in enumerate(plan, start=1):
        a = a_cmd * 10.0
        w = w_cmd * 0.5
        w = max(-G_LAT / v, min(G_LAT / v, w))
        d0 = math.hypot(tx - x, ty - y)
        x, y = x + v * math.cos(b), y + v * math.sin(b)
        v = min(15.0, max(5.0, v + a))
        b = wrap(b + w)
        d1 = math.hypot(tx - x, ty - y)
        _, r, term, trunc, info = env.step(np.array([a_cmd, w_cmd]))
        assert not term and not trunc and info["event"] == "none"
        terms = info["reward_terms"]
        assert terms["approach"] == pytest.approx(d0 - d1, **F32)
        assert terms["motion"] == pytest.approx(v * math.cos(math.atan2(ty - y, tx - x) - b), **F32)
        assert terms["safety"] == 1.0
        assert terms["threats"] == 0.0
        assert terms["outcome"] == pytest.approx(-0.001 * t, **F32)
        want = 0.1 * (d0 - d1) + 0.2 * 1.0 + 0.2 * terms["motion"] + 0.0 - 0.2 * 0.001 * t
        assert r == pytest.approx(want, **F32)
    np.testing.assert_allclose(env.batch.pos[0], [x, y], atol=1e-9)
    assert env.batch.speed[0] == pytest.approx(v)
    assert env.batch.heading[0] == pytest.approx(b)


def test_first_step_numbers_by_hand():
    """The first step of the test above with the arithmetic written out."""
    _, (_, _, _, _, info) = one_step(fmap((100.0, 100.0), (400.0, 500.0)), action=(0.5, 0.4))
    # position (100, 100) + 10 * (cos 0, sin 0) = (110, 100); d0 = |(300, 400)| = 500
    assert info["reward_terms"]["approach"] == pytest.approx(500.0 - math.sqrt(290.0**2 + 400.0**2), **F32)
    # v = 10 + 0.5 * 10 = 15, heading 0 + 0.4 * 0.5 = 0.2 rad
    assert info["reward_terms"]["motion"] == pytest.approx(15.0 * math.cos(math.atan2(400.0, 290.0) - 0.2), **F32)


def test_r_s_uses_elapsed_seconds():
    """With dt = 0.5 s, step t has elapsed 0.5 t seconds: R_s = -0.001 * 0.5 t (not -0.001 t)."""
    env = ManeuverEnv(fmap((100.0, 100.0), (900.0, 500.0)), dt_s=0.5)
    env.reset(seed=0)
    for t in range(1, 6):
        _, _, _, _, info = env.step(np.zeros(2))
        assert info["reward_terms"]["outcome"] == pytest.approx(-0.001 * 0.5 * t, **F32)
    # and the position moved v dt = 5 m per step
    np.testing.assert_allclose(env.batch.pos[0], [125.0, 100.0], atol=1e-9)


def test_r_safe_one_front_ray_sees_a_threat_ahead():
    # After the step the UAV is at (100, 300) heading +x; threat (300, 300) R=50: ray 0 meets its
    # edge 150 m ahead. Rays at +-60 deg pass 200 sin 60 = 173 m from the centre (miss); the rear
    # rays point away. F = (150 + 200 + 200 + min(200, 200, 200)) / (4 * 200) = 0.9375.
    _, (obs, _, _, _, info) = one_step(fmap((90.0, 300.0), (900.0, 100.0), static=[(300.0, 300.0, 50.0)]))
    assert obs[5] == pytest.approx(150.0 / L)
    np.testing.assert_allclose(obs[6:11], 1.0)
    assert info["reward_terms"]["safety"] == pytest.approx(0.9375 - 1.0, **F32)


def test_r_safe_takes_the_minimum_of_the_rear_rays():
    # After the step the UAV is at (505, 300) heading +x; a big threat (300, 300) R=180 behind it.
    # Ray 180: 505 - 480 = 25 m. Rays +-120 (direction (-1/2, +-sqrt3/2)): the centre is 205 m back,
    # 205 sin 60 = 177.5 m off the ray, so they hit at 102.5 - sqrt(180^2 - 177.5^2) = 72.8 m.
    # The front rays point away. F = (200 + 200 + 200 + min(72.8, 25, 72.8)) / 800 = 0.78125.
    _, (obs, _, _, _, info) = one_step(fmap((495.0, 300.0), (900.0, 100.0), static=[(300.0, 300.0, 180.0)]))
    side = 102.5 - math.sqrt(180.0**2 - (205.0 * math.sin(math.radians(60))) ** 2)
    assert obs[8] == pytest.approx(25.0 / L)
    assert obs[7] == pytest.approx(side / L, rel=1e-5) and obs[9] == pytest.approx(side / L, rel=1e-5)
    assert info["reward_terms"]["safety"] == pytest.approx(0.78125 - 1.0, **F32)


def test_r_safe_is_plus_one_when_no_ray_sees_a_threat():
    # A threat 150 m away at 30 deg off the heading, between rays 0 and 60: within L, but each ray
    # passes 150 sin 30 = 75 m from its centre (R = 10), so no ray sees it.
    c = (100.0 + 150.0 * math.cos(math.radians(30)), 300.0 + 150.0 * math.sin(math.radians(30)))
    _, (obs, _, _, _, info) = one_step(fmap((90.0, 300.0), (900.0, 100.0), static=[(*c, 10.0)]))
    np.testing.assert_allclose(obs[5:11], 1.0)
    assert info["reward_terms"]["safety"] == 1.0


def test_r_safe_forward_cone_of_five_rays():
    # fov 60, 5 rays at -30, -15, 0, 15, 30 deg: all front, F = sum / (5 L). Threat (200, 300)
    # R=20, UAV at (100, 300) after the step: ray 0 sees it at 80 m; the 15 deg rays pass
    # 100 sin 15 = 25.9 m from the centre (miss). F = (80 + 4 * 200) / 1000 = 0.88.
    _, (obs, _, _, _, info) = one_step(fmap((90.0, 300.0), (900.0, 100.0), static=[(200.0, 300.0, 20.0)]),
                                       n_rays=5, fov_deg=60)
    np.testing.assert_allclose(obs[5:10], [1.0, 1.0, 80.0 / L, 1.0, 1.0], rtol=1e-6)
    assert info["reward_terms"]["safety"] == pytest.approx(0.88 - 1.0, **F32)


def test_r_safe_forward_cone_of_six_rays():
    # fov 60, 6 rays at -30, -18, -6, 6, 18, 30 deg. Same threat, centre D = 100 m dead ahead:
    # the +-6 deg rays pass 100 sin 6 = 10.45 m < 20 from its centre and meet the edge at
    # 100 cos 6 - sqrt(20^2 - (100 sin 6)^2) = 82.4 m; the +-18 deg rays pass 30.9 m off (miss).
    # F = (2 * 82.4 + 4 * 200) / (6 * 200).
    _, (obs, _, _, _, info) = one_step(fmap((90.0, 300.0), (900.0, 100.0), static=[(200.0, 300.0, 20.0)]),
                                       fov_deg=60)
    s6 = math.radians(6)
    hit = 100 * math.cos(s6) - math.sqrt(20.0**2 - (100 * math.sin(s6)) ** 2)
    np.testing.assert_allclose(obs[5:11], [1.0, 1.0, hit / L, hit / L, 1.0, 1.0], rtol=1e-5)
    assert info["reward_terms"]["safety"] == pytest.approx((2 * hit + 4 * L) / (6 * L) - 1.0, **F32)


def test_r_safe_with_a_single_ray():
    # n_rays = 1: one ray dead ahead, a front ray; F = l_1 / L. Threat ahead at 80 m: F = 0.4.
    _, (obs, _, _, _, info) = one_step(fmap((90.0, 300.0), (900.0, 100.0), static=[(200.0, 300.0, 20.0)]),
                                       n_rays=1)
    assert obs.shape == (9,) and obs[5] == pytest.approx(80.0 / L)
    assert info["reward_terms"]["safety"] == pytest.approx(0.4 - 1.0, **F32)
    # the same threat behind the single ray is not seen: +1
    _, (_, _, _, _, info) = one_step(fmap((290.0, 300.0), (900.0, 100.0), static=[(200.0, 300.0, 20.0)]),
                                     n_rays=1)
    assert info["reward_terms"]["safety"] == 1.0


# ---------------------------------------------------------------------------------------------
# 2. Ray layout.


def test_six_rays_around_point_in_the_documented_directions():
    deg = np.rad2deg(WorldConfig(n_rays=6).ray_offsets_rad)
    want = np.array([0.0, 60.0, 120.0, 180.0, -120.0, -60.0])
    assert deg.shape == (6,)
    # the same directions (modulo 360)
    np.testing.assert_allclose(np.cos(np.deg2rad(deg)), np.cos(np.deg2rad(want)), atol=1e-12)
    np.testing.assert_allclose(np.sin(np.deg2rad(deg)), np.sin(np.deg2rad(want)), atol=1e-12)


def test_six_ray_offsets_are_the_documented_values():
    """docs: "at 0, 60, 120, 180, -120, -60 degrees from the heading" (angles in (-180, 180])."""
    deg = np.rad2deg(WorldConfig(n_rays=6).ray_offsets_rad)
    np.testing.assert_allclose(deg, [0.0, 60.0, 120.0, 180.0, -120.0, -60.0], atol=1e-9)


def test_forward_cone_offsets_and_front_mask():
    np.testing.assert_allclose(np.rad2deg(WorldConfig(n_rays=5, fov_deg=60).ray_offsets_rad),
                               np.linspace(-30.0, 30.0, 5), atol=1e-12)
    assert WorldConfig(n_rays=6).front_ray_mask.tolist() == [True, True, False, False, False, True]
    assert WorldConfig(n_rays=5, fov_deg=60).front_ray_mask.all()
    assert WorldConfig(n_rays=1).front_ray_mask.tolist() == [True]


# ---------------------------------------------------------------------------------------------
# 3. Which event wins within one step. All: 15 m/s along +x from (100, 300), target (130, 300),
# whose 20 m arrival circle is met at x = 110 (s = 2/3 of the step).


def test_threat_entered_before_the_arrival_circle_is_a_collision():
    # Threat (104, 300) R=2 is entered at x = 102 (s = 2/15), before x = 110.
    env, (_, _, term, trunc, info) = one_step(fmap((100.0, 300.0), (130.0, 300.0), speed=15.0,
                                                   static=[(104.0, 300.0, 2.0)]))
    assert term and not trunc and info["event"] == "collision" and not info["is_success"]
    np.testing.assert_allclose(env.batch.pos[0], [102.0, 300.0], atol=1e-9)
    assert info["reward_terms"]["threats"] == -50.0 and info["reward_terms"]["outcome"] == -5.0
    assert info["reward_terms"]["approach"] == pytest.approx(2.0, **F32)  # 30 -> 28 m from the target
    assert info["cost"] == 1.0


def test_arrival_circle_reached_before_a_threat_is_an_arrival():
    # Threat (114, 300) R=2 would be entered at x = 112 (s = 0.8), after the arrival at x = 110.
    env, (_, _, term, trunc, info) = one_step(fmap((100.0, 300.0), (130.0, 300.0), speed=15.0,
                                                   static=[(114.0, 300.0, 2.0)]))
    assert term and not trunc and info["event"] == "arrival" and info["is_success"]
    np.testing.assert_allclose(env.batch.pos[0], [110.0, 300.0], atol=1e-9)
    assert info["reward_terms"]["outcome"] == 60.0
    assert info["reward_terms"]["approach"] == pytest.approx(10.0, **F32)  # 30 -> 20 m
    # the flown part ends 4 m from the centre: clearance 4 - 2 = 2 m (the full step would enter it)
    assert info["clearance_m"] == pytest.approx(2.0) and info["cost"] == 1.0


def test_a_tie_between_threat_and_arrival_counts_as_collision():
    """Threat (120, 300) R=10 is tangent (from inside) to the arrival circle (130, 300) r=20 at
    (110, 300): both circles are first met at x = 110. In integers the contact roots are both
    exactly 150/225 (threat: b = -300, disc = 22500; arrival: b = -450, disc = 90000; a = 225),
    so the two contacts tie in floating point too. Control: R = 9.9 (edge at 110.1) is an arrival."""
    env, (_, _, term, _, info) = one_step(fmap((100.0, 300.0), (130.0, 300.0), speed=15.0,
                                               static=[(120.0, 300.0, 10.0)]))
    assert term and info["event"] == "collision"
    np.testing.assert_allclose(env.batch.pos[0], [110.0, 300.0], atol=1e-9)
    _, (_, _, term, _, info) = one_step(fmap((100.0, 300.0), (130.0, 300.0), speed=15.0,
                                             static=[(120.0, 300.0, 9.9)]))
    assert term and info["event"] == "arrival"


def test_arrival_before_leaving_the_arena_is_an_arrival():
    # From (990, 300) at 15 m/s along +x the border x = 1000 is crossed at s = 10/15. Target
    # (1000, 319), 21.5 m from the start: its circle is met where (x - 1000)^2 + 19^2 = 20^2,
    # x = 1000 - sqrt(39) = 993.76 (s = 0.25), before the border.
    env, (obs, _, term, trunc, info) = one_step(fmap((990.0, 300.0), (1000.0, 319.0), speed=15.0))
    assert term and not trunc and info["event"] == "arrival"
    np.testing.assert_allclose(env.batch.pos[0], [1000.0 - math.sqrt(39.0), 300.0], atol=1e-9)
    assert obs[0] <= 1.0
    assert info["reward_terms"]["outcome"] == 60.0 and info["reward_terms"]["threats"] == 0.0
    assert info["cost"] == 0.0


def test_collision_before_leaving_the_arena_is_a_collision():
    # Threat (996, 300) R=3 entered at x = 993, before the border at x = 1000.
    env, (_, _, term, _, info) = one_step(fmap((990.0, 300.0), (500.0, 300.0), speed=15.0,
                                               static=[(996.0, 300.0, 3.0)]))
    assert term and info["event"] == "collision"
    np.testing.assert_allclose(env.batch.pos[0], [993.0, 300.0], atol=1e-9)


# ---------------------------------------------------------------------------------------------
# 4. Cost and clearance over the part of the step flown.


def test_cost_and_clearance_stop_at_the_arrival_point():
    # Arrival at (110, 300) (s = 2/3). A threat (122, 292) R=3 lies beyond the target side: the
    # full step (to 115, 300) would pass sqrt(7^2 + 8^2) - 3 = 7.6 m from its edge (a cost), the
    # flown part only sqrt(12^2 + 8^2) - 3 = 11.4 m (its end point is the closest, no cost).
    _, (_, _, term, _, info) = one_step(fmap((100.0, 300.0), (130.0, 300.0), speed=15.0,
                                             static=[(122.0, 292.0, 3.0)]))
    assert term and info["event"] == "arrival"
    flown = LineString([(100.0, 300.0), (110.0, 300.0)]).distance(Point(122.0, 292.0)) - 3.0
    full = LineString([(100.0, 300.0), (115.0, 300.0)]).distance(Point(122.0, 292.0)) - 3.0
    assert flown == pytest.approx(math.sqrt(208.0) - 3.0) and full < 10.0
    assert info["clearance_m"] == pytest.approx(flown, abs=1e-9)
    assert info["cost"] == 0.0


def test_cost_and_clearance_of_a_moving_threat_over_the_flown_part():
    # The same arrival at s = 2/3; a threat (122, 292) R=3 moving at (-3, 0) m/s. In its frame the
    # UAV flies from (100, 300) - (122, 292) along (15 + 3, 0) * 2/3 = (12, 0): to (-10, 8). Closest
    # approach sqrt(10^2 + 8^2) - 3 = 9.8 m < d_safe: a cost (the static one above was 11.4 m).
    _, (_, _, term, _, info) = one_step(fmap((100.0, 300.0), (130.0, 300.0), speed=15.0,
                                             moving=[(122.0, 292.0, 3.0, -3.0, 0.0)]))
    assert term and info["event"] == "arrival"
    assert info["clearance_m"] == pytest.approx(math.sqrt(164.0) - 3.0, abs=1e-9)
    assert info["cost"] == 1.0


# ---------------------------------------------------------------------------------------------
# 5. The avoidance bonus R_p, with a 50 m warning band. Flights go at 10 m/s along y = 300 from
# x = 50 (x = 50 + 10 t after step t) toward a target at (950, 300) (reached at step 88).


def _rp_series(m, n, **overrides):
    env = ManeuverEnv(m, reward=ENGAGE, **overrides)
    env.reset(seed=0)
    infos = fly(env, n)
    return env, [i["reward_terms"]["threats"] for i in infos], infos


def test_passing_30m_from_an_edge_pays_once_on_leaving_the_band():
    # Threat (495, 350) R=20: nearest approach 50 - 20 = 30 m. Its edge is within 50 m for
    # |x - 495| < sqrt(70^2 - 50^2) = 48.99: engaged at x = 450 (step 40, edge 47.3 m), still
    # engaged at x = 540 (step 49, edge 47.3 m), left at x = 550 (step 50, edge 54.3 m).
    env, rp, infos = _rp_series(fmap((50.0, 300.0), (950.0, 300.0), static=[(495.0, 350.0, 20.0)]), 70)
    assert len(rp) == 70
    assert rp == [0.0] * 49 + [100.0] + [0.0] * 20
    assert all(i["cost"] == 0.0 for i in infos)  # never within d_safe
    assert env.batch.threats_avoided[0] == 1


def test_passing_100m_from_an_edge_pays_nothing():
    # Threat (495, 420) R=20: the edge stays >= 100 m > 50 m away; never engaged.
    env, rp, _ = _rp_series(fmap((50.0, 300.0), (950.0, 300.0), static=[(495.0, 420.0, 20.0)]), 80)
    assert len(rp) == 80 and rp == [0.0] * 80
    assert env.batch.threats_avoided[0] == 0


def test_a_threat_within_the_band_at_the_start_never_pays():
    # Threat (90, 340) R=10: edge sqrt(40^2 + 40^2) - 10 = 46.6 m < 50 at the start (50, 300). The
    # flight passes it (edge 30 m at x = 90) and leaves the band at x = 140: no bonus.
    _, rp, _ = _rp_series(fmap((50.0, 300.0), (950.0, 300.0), static=[(90.0, 340.0, 10.0)]), 30)
    assert len(rp) == 30 and rp == [0.0] * 30
    # Control: the same flight from x = 0 (edge 88.5 m at the start) engages it at x = 50 (step 5)
    # and pays on leaving at x = 140 (step 14).
    _, rp, _ = _rp_series(fmap((0.0, 300.0), (950.0, 300.0), static=[(90.0, 340.0, 10.0)]), 30)
    assert rp == [0.0] * 13 + [100.0] + [0.0] * 16


def test_an_engaged_threat_pays_on_arrival():
    # From (55, 300) toward the target (300, 300): the step 275 -> 285 (step 23) arrives at x = 280.
    # Threat (300, 345) R=10: engaged from x = 265 (edge 47.0 m), edge 39.2 m at the arrival point.
    _, rp, infos = _rp_series(fmap((55.0, 300.0), (300.0, 300.0), static=[(300.0, 345.0, 10.0)]), 40)
    assert len(rp) == 23 and infos[-1]["event"] == "arrival"
    assert rp == [0.0] * 22 + [100.0]
    assert infos[-1]["reward_terms"]["outcome"] == 60.0
    # Control: a threat that never comes within 50 m (edge >= 65 m) pays nothing on arrival.
    _, rp, infos = _rp_series(fmap((55.0, 300.0), (300.0, 300.0), static=[(300.0, 375.0, 10.0)]), 40)
    assert infos[-1]["event"] == "arrival" and rp == [0.0] * 23


def test_no_bonus_in_a_collision_step():
    # The 30 m pass above would pay at step 50. A second threat (555, 300) R=10 is entered during
    # step 50 at x = 545, where the first threat's edge is sqrt(50^2 + 50^2) - 20 = 50.7 m >= 50
    # (it would count as avoided there): the step pays the collision penalty only.
    env, rp, infos = _rp_series(fmap((50.0, 300.0), (950.0, 300.0),
                                     static=[(495.0, 350.0, 20.0), (555.0, 300.0, 10.0)]), 70)
    assert len(rp) == 50 and infos[-1]["event"] == "collision"
    np.testing.assert_allclose(env.batch.pos[0], [545.0, 300.0], atol=1e-9)
    assert rp == [0.0] * 49 + [-50.0]
    assert env.batch.threats_avoided[0] == 0


def test_no_bonus_in_an_out_of_bounds_step():
    # The 30 m pass in an arena 545 m long: step 50 (540 -> 550) leaves it, ending at x = 550 where
    # the threat's edge is 54.3 m (it would count as avoided): out-of-bounds penalty only.
    _, rp, infos = _rp_series(fmap((50.0, 300.0), (300.0, 550.0), static=[(495.0, 350.0, 20.0)],
                                   arena=Arena(length_m=545.0, width_m=600.0)), 70)
    assert len(rp) == 50 and infos[-1]["event"] == "out_of_bounds"
    assert rp == [0.0] * 49 + [-50.0]


# ---------------------------------------------------------------------------------------------
# 6. Moving threats fold back into the arena however fast they move.


def _triangle(x: float, size: float) -> float:
    m = x % (2 * size)
    return m if m <= size else 2 * size - m


def test_very_fast_threats_stay_in_the_arena():
    # 2500 m/s along x (2.5 arena lengths per step) and 3100 m/s along y (5 widths per step), both
    # far from the UAV's line y = 300, x <= 550.
    m = fmap((50.0, 300.0), (950.0, 300.0),
             moving=[(500.0, 100.0, 10.0, 2500.0, 0.0), (900.0, 500.0, 5.0, 0.0, 3100.0)])
    env = ManeuverEnv(m)
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, term, trunc, info = env.step(np.zeros(2))
        assert not term and not trunc, info["event"]
        pos, vel = env.batch.threat_pos[0], env.batch.threat_vel[0]
        assert np.all(pos[:, 0] >= 0.0) and np.all(pos[:, 0] <= 1000.0), (t, pos)
        assert np.all(pos[:, 1] >= 0.0) and np.all(pos[:, 1] <= 600.0), (t, pos)
        np.testing.assert_allclose(np.hypot(vel[:, 0], vel[:, 1]), [2500.0, 3100.0], rtol=1e-12)
        # the centre follows the mirror image of its straight path (a triangle wave)
        assert pos[0, 0] == pytest.approx(_triangle(500.0 + 2500.0 * t, 1000.0), abs=1e-6)
        assert pos[1, 1] == pytest.approx(_triangle(500.0 + 3100.0 * t, 600.0), abs=1e-6)
        assert pos[0, 1] == 100.0 and pos[1, 0] == 900.0
    xy = env.flight().threat_xy_m
    assert xy.shape == (51, 2, 2)
    assert np.all((xy[..., 0] >= 0) & (xy[..., 0] <= 1000) & (xy[..., 1] >= 0) & (xy[..., 1] <= 600))


# ---------------------------------------------------------------------------------------------
# 7. The multi-core kernels fly what the single env flies.


DISTURBED = {"wind_mps": 3.0, "gust_std_mps": 1.0, "ray_noise_frac": 0.1, "ray_dropout_prob": 0.1,
             "position_noise_m": 2.0, "heading_noise_deg": 2.0, "action_delay_steps": 2,
             "threat_speed_jitter_frac": 0.2, "threat_heading_jitter_deg": 20.0}


@pytest.mark.parametrize("disturbances", [None, DISTURBED], ids=["still", "disturbed"])
def test_parallel_kernels_match_the_single_env(disturbances):
    """The single env runs the one-core kernels; a batch of 128 the multi-core ones (whose per-env
    calls must write through the WorldState / StepOutputs fields exactly as the one-core loop does)."""
    assert physics.PARALLEL_MIN_BATCH == 64
    n, steps, seed = 128, 200, 5
    kw = {} if disturbances is None else {"disturbances": disturbances}
    venv = ManeuverVectorEnv(n, "paper-15", seed=seed, **kw)
    assert venv._step_kernel is physics.step_kernel  # the multi-core variant is the one under test
    assert venv.disturbed == (disturbances is not None)
    rng = np.random.default_rng(1234)
    actions = rng.uniform(-1.0, 1.0, (steps, n, 2))
    obs0, _ = venv.reset()
    rows = [venv.step(actions[t])[:4] for t in range(steps)]
    sample = [0, 1, 31, 63, 64, 90, 126, 127]
    ended_early = 0
    for i in sample:
        env = ManeuverEnv("paper-15", **kw)
        o, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(o, obs0[i])
        for t in range(steps):
            o, r, term, trunc, _ = env.step(actions[t, i])
            v_obs, v_rew, v_term, v_trunc = (x[i] for x in rows[t])
            np.testing.assert_array_equal(o, v_obs, err_msg=f"sub-env {i}, step {t}")
            assert r == float(v_rew), (i, t)
            assert (term, trunc) == (bool(v_term), bool(v_trunc)), (i, t)
            if term or trunc:  # NEXT_STEP: the batch's next step of sub-env i only resets it
                ended_early += 1
                break
    assert ended_early > 0  # the cut-off at the first episode end was exercised


# ---------------------------------------------------------------------------------------------
# 8. SB3 adapter infos.


def test_sb3_infos_carry_event_cost_and_terms_every_step():
    pytest.importorskip("stable_baselines3")
    venv = hppo_uav.make_sb3_vec_env(4, "paper-5", seed=0, max_steps=12)
    venv.reset()
    rng = np.random.default_rng(0)
    w = np.array(WorldConfig().reward.weight_vector())
    plain_steps = ended = 0
    for _ in range(30):
        venv.step_async(rng.uniform(-1.0, 1.0, (4, 2)))
        _, reward, done, infos = venv.step_wait()
        assert len(infos) == 4
        for i, info in enumerate(infos):
            assert info["event"] in EVENT_NAMES
            assert info["cost"] in (0.0, 1.0)
            assert set(info["reward_terms"]) == set(TERM_NAMES)
            terms = np.array([info["reward_terms"][k] for k in TERM_NAMES], dtype=np.float64)
            assert np.all(np.isfinite(terms))
            assert reward[i] == pytest.approx(terms @ w, rel=1e-5, abs=1e-4)
            assert ("terminal_observation" in info) == bool(done[i])
            if done[i]:
                ended += 1
                assert info["event"] != "none"
            else:
                plain_steps += 1
                assert info["event"] == "none"
    assert plain_steps > 0 and ended > 0


# ---------------------------------------------------------------------------------------------
# 9. Bad actions.


def test_nan_or_inf_actions_are_refused_naming_the_sub_env():
    venv = ManeuverVectorEnv(4, "paper-5", seed=0)
    venv.reset()
    a = np.zeros((4, 2))
    a[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"sub-envs 2\b"):
        venv.step(a)
    a = np.zeros((4, 2))
    a[1, 0] = np.inf
    a[3, 1] = -np.inf
    with pytest.raises(ValueError, match=r"sub-envs 1, 3\b"):
        venv.step(a)
    single = ManeuverEnv("paper-5")
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"sub-envs 0\b"):
        single.step(np.array([np.nan, 0.0]))


@pytest.mark.parametrize("shape", [(3, 2), (4,), (4, 3), (2, 4), (4, 2, 1)])
def test_wrongly_shaped_actions_are_refused(shape):
    venv = ManeuverVectorEnv(4, "paper-5", seed=0)
    venv.reset()
    with pytest.raises(ValueError):
        venv.step(np.zeros(shape))


@pytest.mark.parametrize("shape", [(3,), (1,), (2, 2)])
def test_wrongly_shaped_single_actions_are_refused(shape):
    env = ManeuverEnv("paper-5")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.zeros(shape))


# ---------------------------------------------------------------------------------------------
# 10. Fixed maps refused at construction.


@pytest.mark.parametrize("target", [(110.0, 300.0), (100.0, 300.0), (115.0, 310.0), (100.0, 280.5)])
def test_start_within_the_arrival_radius_is_refused(target):
    # 10, 0, 18.0 and 19.5 m from the start
    with pytest.raises(UserError, match="arrival radius"):
        ManeuverEnv(fmap((100.0, 300.0), target))
    with pytest.raises(UserError, match="arrival radius"):
        ManeuverVectorEnv(3, fmap((100.0, 300.0), target))


def test_start_just_outside_the_arrival_radius_is_accepted():
    ManeuverEnv(fmap((100.0, 300.0), (120.5, 300.0)))
    # a bigger arrival radius refuses the same map
    with pytest.raises(UserError):
        ManeuverEnv(fmap((100.0, 300.0), (120.5, 300.0)), arrival_radius_m=25.0)


@pytest.mark.parametrize("speed", [4.99, 0.0, 15.01, 30.0])
def test_start_speed_outside_the_limits_is_refused(speed):
    with pytest.raises(UserError, match="speed"):
        ManeuverEnv(fmap((100.0, 300.0), (900.0, 300.0), speed=speed))


@pytest.mark.parametrize("speed", [5.0, 15.0, 10.0])
def test_start_speed_within_the_limits_is_accepted(speed):
    env = ManeuverEnv(fmap((100.0, 300.0), (900.0, 300.0), speed=speed))
    obs, _ = env.reset(seed=0)
    assert obs[2] == pytest.approx(speed / 15.0)


def test_start_speed_checked_against_the_configured_limits():
    m = fmap((100.0, 300.0), (900.0, 300.0), speed=20.0)
    ManeuverEnv(m, max_speed_mps=25.0)
    with pytest.raises(UserError):
        ManeuverEnv(fmap((100.0, 300.0), (900.0, 300.0), speed=6.0), min_speed_mps=7.0)


# ---------------------------------------------------------------------------------------------
# 9. Reward weights by term name.


def test_weights_by_name_with_the_former_formats_still_read():
    from hppo_uav.world.config import FORMER_TERM_NAMES, TERM_SYMBOLS, RewardConfig

    assert set(TERM_SYMBOLS) == set(TERM_NAMES) == set(FORMER_TERM_NAMES.values())
    paper = RewardConfig().weights
    assert RewardConfig(weights={"safety": 0.5}).weights == {**paper, "safety": 0.5}  # the rest: the paper's
    # the former formats: a list of five in term order, and the short names (as earlier runs wrote them)
    assert RewardConfig(weights=[1, 2, 3, 4, 5]).weight_vector() == (1.0, 2.0, 3.0, 4.0, 5.0)
    assert RewardConfig(weights={"p": 0.9, "s": "1e-1"}).weights == {**paper, "threats": 0.9, "outcome": 0.1}
    old = {"reward": {"weights": [0.1, 0.2, 0.2, 0.3, 0.2], "arrival_bonus": 60.0}}  # a shipped policy's world
    assert WorldConfig.from_dict(old) == WorldConfig()
    for bad, why in (({"speed": 1.0}, "unknown reward term 'speed'"), ([1, 2], "must have 5 numbers"),
                     ({"safety": "x"}, "expected a number")):
        with pytest.raises(UserError, match=why):
            RewardConfig(weights=bad)


def test_the_reward_is_the_named_sum_and_a_weight_moves_only_its_term():
    """Zero every weight but one: the reward is that term alone (the kernel reads each weight by name)."""
    actions = np.random.default_rng(3).uniform(-1, 1, (40, 3, 2))
    for name in TERM_NAMES:
        env = ManeuverVectorEnv(3, "paper-10", seed=2, reward={"weights": {n: float(n == name) for n in TERM_NAMES}})
        env.reset(seed=2)
        for a in actions:
            _, reward, _, _, info = env.step(a)
            np.testing.assert_array_equal(reward, info["reward_terms"][name], err_msg=name)


def test_motion_from_gain_pays_nothing_for_circling_the_target():
    # Accelerate for 20 steps, then hold the hardest left turn: at 15 m/s the UAV circles a point at
    # about 38 m (outside the 20 m arrival radius). With the target at that point, the paper's
    # R_mot = v cos(phi), read with the heading after each step's turn, pays about 2.9 per step of
    # the orbit while the distance to the target does not change; motion_from_gain pays the metres
    # closed per second, d(t-1) - d(t) (measured here with shapely), so the orbit earns nothing.
    actions = [(1.0, 0.0)] * 20 + [(0.0, 1.0)] * 100

    def orbit(target, **reward):
        env = ManeuverEnv(fmap((100.0, 300.0), target), max_steps=600, reward=reward)
        env.reset(seed=0)
        infos = [fly(env, 1, a)[0] for a in actions]
        assert [i["event"] for i in infos] == ["none"] * len(actions)
        return np.array(env._history["pos"]), [i["reward_terms"]["motion"] for i in infos]

    pos, _ = orbit((900.0, 500.0))
    ring = pos[40:]
    centre = tuple((ring.min(axis=0) + ring.max(axis=0)) / 2)
    pos, paper = orbit(centre)
    distance = [Point(*p).distance(Point(*centre)) for p in pos]
    assert 30.0 < min(distance[41:]) and max(distance[41:]) - min(distance[41:]) < 1.0  # a circle round it
    gain = orbit(centre, motion_from_gain=True)[1]
    assert sum(paper[40:]) / len(paper[40:]) == pytest.approx(2.9, abs=0.1)
    closed = [distance[k] - distance[k + 1] for k in range(len(actions))]  # dt = 1 s
    assert gain == pytest.approx(closed, **F32)
    assert abs(sum(gain[40:])) < 1.0
    with pytest.raises(UserError, match=r"reward\.motion_from_gain: expected true or false"):
        ManeuverEnv(fmap((100.0, 300.0), centre), reward={"motion_from_gain": "yes"})
