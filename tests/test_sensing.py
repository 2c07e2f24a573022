"""The sensing options, the aligned reward and the safety shield (docs/environment.md).

Expected numbers are worked out by hand from the documented formulas, or by shapely (the border
rays), never read back from the simulator. The paper's defaults are pinned elsewhere
(tests/test_engine.py, tests/test_world_terms.py); here each option is checked on its own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from hppo_uav import ManeuverEnv, Threat, WorldConfig
from hppo_uav.controllers.shield import Shield, ShieldConfig
from hppo_uav.envs.vector import ManeuverVectorEnv
from hppo_uav.errors import UserError
from hppo_uav.world import physics
from hppo_uav.world.scenario import Arena, FixedMap

L = 200.0
F32 = {"rel": 1e-5, "abs": 1e-6}


def fmap(start, target, heading_deg=0.0, speed=10.0, static=(), moving=(), arena=None) -> FixedMap:
    kw = {} if arena is None else {"arena": arena}
    return FixedMap(start_xy_m=tuple(map(float, start)), target_xy_m=tuple(map(float, target)),
                    heading_deg=float(heading_deg), speed_mps=float(speed),
                    static_threats=tuple(Threat(*map(float, t)) for t in static),
                    moving_threats=tuple(Threat(*map(float, t)) for t in moving), name="sensing-map", **kw)


# ---------------------------------------------------------------------------------------------
# Layouts.


@pytest.mark.parametrize("fields, size", [
    ({}, 5 + 6 + 3),
    ({"angles": "sincos"}, 6 + 6 + 4),
    ({"border_rays": True}, 5 + 12 + 3),
    ({"ray_closing_speed": True}, 5 + 12 + 3),
    ({"observation": "rich"}, 5 + 18 + 4),
    ({"observation": "rich", "angles": "sincos", "border_rays": True, "ray_closing_speed": True, "n_rays": 8},
     6 + 8 * 5 + 4 + 1),
    ({"tracked_threats": 3}, 5 + 6 + 3 + 21),
    ({"observation": "rich", "tracked_threats": 2}, 5 + 18 + 4 + 14),
])
def test_layout_parts_tile_the_observation(fields, size):
    cfg = WorldConfig.from_dict(fields)
    lay = cfg.observation_layout()
    assert cfg.observation_size() == size
    covered = np.zeros(size, int)
    for name in ("own", "rays", "border_rays", "ray_velocities", "ray_closing_speed", "target", "target_distance",
                 "tracked_threats"):
        if name in lay:
            covered[lay[name]] += 1
    assert covered.tolist() == [1] * size
    assert lay["heading"].start == 3 and lay["bearing"].start == lay["target"].start + 2


def test_the_paper_layout_is_unchanged():
    lay = WorldConfig().observation_layout()
    assert (lay["own"], lay["rays"], lay["target"]) == (slice(0, 5), slice(5, 11), slice(11, 14))


def test_unknown_options_are_named():
    with pytest.raises(UserError, match="angles must be one of scaled, sincos"):
        WorldConfig.from_dict({"angles": "degrees"})
    with pytest.raises(UserError, match=r"reward\.mode must be one of paper, aligned"):
        WorldConfig.from_dict({"reward": {"mode": "nice"}})
    assert WorldConfig.from_dict({"reward": "aligned"}).reward.mode == "aligned"


# ---------------------------------------------------------------------------------------------
# Sin/cos angles.


def test_sincos_heading_and_bearing():
    # Heading 150 deg; target at +(−400, −300) from the start: azimuth 216.87 deg, bearing 66.87 deg.
    env = ManeuverEnv(fmap((500.0, 400.0), (100.0, 100.0), heading_deg=150.0), angles="sincos")
    obs, _ = env.reset(seed=0)
    b = math.radians(150.0)
    phi = math.atan2(-300.0, -400.0) + 2 * math.pi - b
    assert obs[3:5] == pytest.approx([math.cos(b), math.sin(b)], **F32)
    assert obs[5] == 0.0  # time
    assert obs[-2:] == pytest.approx([math.cos(phi), math.sin(phi)], **F32)
    assert obs[-4:-2] == pytest.approx([0.1, 100.0 / 600.0], **F32)
    np.testing.assert_allclose(env.config.read_angle(obs[None, :].astype(np.float64), "heading"), [b], atol=1e-6)


def test_sincos_is_continuous_where_the_scaled_angle_jumps():
    # Circle at 5 m/s turning 0.5 rad/s (radius 10 m) far from the target: heading and bearing pass
    # through 180 degrees, where the scaled entries jump from about +1 to -1; each sin/cos pair
    # moves by the chord of one step's turn, 2 sin(0.25) = 0.49.
    m = fmap((500.0, 300.0), (900.0, 300.0), speed=5.0)
    scaled, sincos = ManeuverEnv(m), ManeuverEnv(m, angles="sincos")
    a, _ = scaled.reset(seed=0)
    c, _ = sincos.reset(seed=0)
    heading_scaled, bearing_scaled, heading_pair, bearing_pair = [], [], [], []
    for _ in range(30):
        a2, *_ = scaled.step(np.array([-1.0, 1.0]))
        c2, *_ = sincos.step(np.array([-1.0, 1.0]))
        heading_scaled.append(abs(a2[3] - a[3]))
        bearing_scaled.append(abs(a2[-1] - a[-1]))
        heading_pair.append(float(np.hypot(*(c2[3:5] - c[3:5]))))
        bearing_pair.append(float(np.hypot(*(c2[-2:] - c[-2:]))))
        a, c = a2, c2
    assert max(heading_scaled) > 1.5 and max(bearing_scaled) > 1.5
    assert max(heading_pair) < 0.6 and max(bearing_pair) < 0.6


# ---------------------------------------------------------------------------------------------
# Border rays.


def _border_oracle(x, y, heading, offsets, length, width):
    """Range along each ray to the arena's edge, by shapely: the ray segment of length L against
    the boundary of the arena's box."""
    edge = box(0.0, 0.0, length, width).exterior
    out = []
    for off in offsets:
        a = heading + off
        ray = LineString([(x, y), (x + L * math.cos(a), y + L * math.sin(a))])
        hit = ray.intersection(edge)
        out.append(L if hit.is_empty else min(L, Point(x, y).distance(hit)))
    return np.array(out)


def test_border_rays_by_hand_near_a_corner():
    # At (50, 40) heading 0 in 1000 x 600: ray 180 deg meets x = 0 after 50 m; rays at -60 and
    # -120 deg meet y = 0 after 40 / sin(60) = 46.19 m; ray 120 deg meets x = 0 after 50 / cos(60)
    # = 100 m; rays at 0 and 60 deg see nothing within 200 m.
    env = ManeuverEnv(fmap((50.0, 40.0), (900.0, 300.0)), border_rays=True)
    obs, _ = env.reset(seed=0)
    lay = env.config.observation_layout()
    s60 = 40.0 / math.sin(math.radians(60))
    assert obs[lay["border_rays"]] == pytest.approx([1.0, 1.0, 0.5, 0.25, s60 / L, s60 / L], **F32)
    assert obs[lay["rays"]].tolist() == [1.0] * 6  # the threat rays stay blind to the border


def test_border_rays_against_shapely():
    rng = np.random.default_rng(3)
    cfg = WorldConfig(border_rays=True, n_rays=16)
    length, width = 1000.0, 600.0
    compared = 0
    for _ in range(300):
        x, y = rng.uniform(-20, length + 20), rng.uniform(-20, width + 20)
        h = rng.uniform(-math.pi, math.pi)
        got = np.array([physics.ray_border_distance(x, y, math.cos(h + o), math.sin(h + o), length, width, L)
                        for o in cfg.ray_offsets_rad])
        if not (0 <= x <= length and 0 <= y <= width):
            assert got.tolist() == [0.0] * 16
            continue
        np.testing.assert_allclose(got, _border_oracle(x, y, h, cfg.ray_offsets_rad, length, width), atol=1e-7)
        compared += 16
    assert compared > 3000


# ---------------------------------------------------------------------------------------------
# Closing speed.


def test_closing_speed_of_a_threat_coming_head_on_and_one_crossing():
    # UAV at (100, 300), heading +x at 12 m/s. Threat A ahead at (200, 300) R 20 moving -x at 3 m/s:
    # ray 0 meets it at 80 m and closes at 12 + 3 = 15 m/s. Threat B left at (100, 400) R 30 moving
    # +x at 4 m/s: the six rays at 60 and 120 deg pass 100 sin(30 deg) = 50 m > 30 m from its centre.
    m = fmap((100.0, 300.0), (900.0, 300.0), speed=12.0, moving=[(200.0, 300.0, 20.0, -3.0, 0.0),
                                                                 (100.0, 400.0, 30.0, 4.0, 0.0)])
    env = ManeuverEnv(m, ray_closing_speed=True)
    obs, _ = env.reset(seed=0)
    lay = env.config.observation_layout()
    rays = obs[lay["rays"]]
    assert rays[0] == pytest.approx(80.0 / L, **F32) and np.all(rays[1:] == 1.0)
    assert obs[lay["ray_closing_speed"]] == pytest.approx([15.0 / 15.0, 0, 0, 0, 0, 0], **F32)
    # With 4 rays (0, 90, 180, -90): ray 90 deg meets B at 70 m and closes at (12 - 4, 0) . (0, 1) = 0.
    env4 = ManeuverEnv(m, ray_closing_speed=True, n_rays=4)
    obs4, _ = env4.reset(seed=0)
    lay4 = env4.config.observation_layout()
    assert obs4[lay4["rays"]] == pytest.approx([80 / L, 70 / L, 1.0, 1.0], **F32)
    assert obs4[lay4["ray_closing_speed"]] == pytest.approx([1.0, 0.0, 0.0, 0.0], **F32)


def test_closing_speed_of_a_threat_moving_away_is_negative():
    # Threat ahead moving +x at 20 m/s, UAV at 10 m/s: closing 10 - 20 = -10 m/s.
    m = fmap((100.0, 300.0), (900.0, 300.0), speed=10.0, moving=[(250.0, 300.0, 20.0, 20.0, 0.0)])
    env = ManeuverEnv(m, ray_closing_speed=True)
    obs, _ = env.reset(seed=0)
    assert obs[env.config.observation_layout()["ray_closing_speed"]][0] == pytest.approx(-10.0 / 15.0, **F32)


# ---------------------------------------------------------------------------------------------
# The tracker's picture (tracked_threats).


def test_tracked_threats_by_hand_nearest_edge_first_and_beyond_range_left_out():
    # UAV at (100, 300) heading +y (90 deg) at 10 m/s. A: centre (100, 420) R 20, moving +x at 3 m/s:
    # edge 100 m dead ahead. B: centre (160, 300) R 50 (static): edge 10 m, on the right. C: centre
    # (100, 30) R 60: edge 210 m > L, beyond range. With k = 3 the third slot stays empty.
    m = fmap((100.0, 300.0), (900.0, 300.0), heading_deg=90.0, static=[(160.0, 300.0, 50.0), (100.0, 30.0, 60.0)],
             moving=[(100.0, 420.0, 20.0, 3.0, 0.0)])
    env = ManeuverEnv(m, tracked_threats=3)
    obs, _ = env.reset(seed=0)
    rows = obs[env.config.observation_layout()["tracked_threats"]].reshape(3, 7)
    # B first: edge 10 / L, centre to the right (bearing -90 deg: cos 0, sin -1), 50 / 250, still.
    assert rows[0] == pytest.approx([10 / L, 0.0, -1.0, 50 / 250, 0.0, 0.0, 1.0], **F32)
    # A: edge 100 / L, dead ahead, 20 / 220; moving +x, which is to the UAV's right: left = -3 / 15.
    assert rows[1] == pytest.approx([100 / L, 1.0, 0.0, 20 / 220, 0.0, -3 / 15, 1.0], **F32)
    assert np.all(rows[2] == 0.0)


def test_tracked_threats_match_an_independent_reading_of_the_state_on_random_flights():
    k = 4
    env = ManeuverVectorEnv(16, "paper-15", seed=7, tracked_threats=k, n_rays=16, angles="sincos")
    obs, _ = env.reset()
    cols = env.config.observation_layout()["tracked_threats"]
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(60):
        st = env.state
        for i in range(16):
            centres, radii, vels = st.threat_pos[i], st.threat_radius[i], st.threat_vel[i]
            rel = centres - st.pos[i]
            edge = np.hypot(rel[:, 0], rel[:, 1]) - radii
            seen = [j for j in np.argsort(edge, kind="stable") if radii[j] > 0 and edge[j] < L][:k]
            c, s = math.cos(st.heading[i]), math.sin(st.heading[i])
            want = np.zeros((k, 7))
            for slot, j in enumerate(seen):
                d = math.hypot(*rel[j])
                want[slot] = [max(edge[j], -L) / L, (rel[j, 0] * c + rel[j, 1] * s) / d,
                              (-rel[j, 0] * s + rel[j, 1] * c) / d, radii[j] / (radii[j] + L),
                              (vels[j, 0] * c + vels[j, 1] * s) / 15.0, (-vels[j, 0] * s + vels[j, 1] * c) / 15.0, 1.0]
            assert obs[i, cols].reshape(k, 7) == pytest.approx(want, rel=1e-5, abs=1e-5)
            checked += len(seen)
        assert all(env.single_observation_space.contains(row) for row in obs)
        obs, *_ = env.step(rng.uniform(-1, 1, (16, 2)))
    assert checked > 16 * 60  # the flights do meet threats


def test_tracked_threats_leave_every_other_entry_as_it_was():
    plain = ManeuverVectorEnv(8, "paper-10", seed=2, n_rays=16)
    tracked = ManeuverVectorEnv(8, "paper-10", seed=2, n_rays=16, tracked_threats=2)
    a, _ = plain.reset()
    b, _ = tracked.reset()
    rng = np.random.default_rng(0)
    for _ in range(40):
        assert np.array_equal(a, b[:, :a.shape[1]])
        act = rng.uniform(-1, 1, (8, 2))
        a, ra, *_ = plain.step(act)
        b, rb, *_ = tracked.step(act)
        assert np.array_equal(ra, rb)


def test_tracked_threats_must_be_a_count():
    with pytest.raises(UserError, match="tracked_threats must be an integer >= 0"):
        WorldConfig.from_dict({"tracked_threats": -1})


# ---------------------------------------------------------------------------------------------
# Observation bounds and disturbances with every option on.


ALL_ON = {"observation": "rich", "angles": "sincos", "border_rays": True, "ray_closing_speed": True, "n_rays": 12,
          "tracked_threats": 3}


@pytest.mark.parametrize("disturbances", [{}, {"threat_speed_jitter_frac": 0.5}],
                         ids=["still", "randomised-threat-speeds"])
def test_every_option_stays_in_its_box_on_random_flights(disturbances):
    env = ManeuverVectorEnv(16, "paper-15", seed=4, **ALL_ON, disturbances=disturbances)
    obs, _ = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(150):
        assert all(env.single_observation_space.contains(row) for row in obs)
        obs, *_ = env.step(rng.uniform(-1, 1, (16, 2)))


def test_sensor_disturbances_leave_the_tracked_threats_as_they_are():
    noisy = {"heading_noise_deg": 20.0, "position_noise_m": 5.0, "ray_dropout_prob": 0.5, "ray_noise_frac": 0.1}
    still = ManeuverVectorEnv(8, "paper-15", seed=3, **ALL_ON)
    disturbed = ManeuverVectorEnv(8, "paper-15", seed=3, **ALL_ON, disturbances=noisy)
    cols = still.config.observation_layout()["tracked_threats"]
    a, _ = still.reset()
    b, _ = disturbed.reset()
    rng = np.random.default_rng(2)
    for _ in range(40):
        assert np.array_equal(a[:, cols], b[:, cols]) and not np.array_equal(a, b)
        act = rng.uniform(-1, 1, (8, 2))
        a, *_ = still.step(act)
        b, *_ = disturbed.step(act)


def test_disturbed_sincos_stays_on_the_unit_circle_and_dropout_clears_the_ray_extras():
    env = ManeuverVectorEnv(8, "paper-15", seed=1, **ALL_ON,
                            disturbances={"heading_noise_deg": 20.0, "position_noise_m": 5.0, "ray_dropout_prob": 1.0})
    lay = env.config.observation_layout()
    obs, _ = env.reset()
    for _ in range(30):
        for part in ("heading", "bearing"):
            c = obs[:, lay[part]]
            np.testing.assert_allclose(np.hypot(c[:, 0], c[:, 1]), 1.0, atol=1e-6)
        assert np.all(obs[:, lay["rays"]] == 1.0)
        assert np.all(obs[:, lay["ray_velocities"]] == 0.0) and np.all(obs[:, lay["ray_closing_speed"]] == 0.0)
        # the border rays are those of the position and heading the UAV believes in
        x, y = obs[0, 0] * 1000.0, obs[0, 1] * 600.0
        h = math.atan2(obs[0, 4], obs[0, 3])
        if 0 <= x <= 1000 and 0 <= y <= 600:
            want = _border_oracle(x, y, h, env.config.ray_offsets_rad, 1000.0, 600.0) / L
            np.testing.assert_allclose(obs[0, lay["border_rays"]], want, atol=2e-4)
        obs, *_ = env.step(np.zeros((8, 2)))


# ---------------------------------------------------------------------------------------------
# The aligned reward. Flights at 10 m/s along y = 300 from x = 50 (x = 50 + 10 t after step t).
# The threat (495, 350) R 20 is engaged at x = 450 (edge 47.3 m) and left at x = 550 (step 50).


def _rp(m, n, mode, max_steps=600, **reward):
    env = ManeuverEnv(m, max_steps=max_steps, reward={"mode": mode, "avoid_engage_range_m": 50.0, **reward})
    env.reset(seed=0)
    rp, safe, events = [], [], []
    for _ in range(n):
        _, _, term, trunc, info = env.step(np.zeros(2))
        rp.append(info["reward_terms"]["threats"])
        safe.append(info["reward_terms"]["safety"])
        events.append(info["event"])
        if term or trunc:
            break
    return rp, safe, events


def test_aligned_pays_nothing_for_a_threat_off_the_route():
    # Target straight ahead at (950, 300): the line to it passes 50 m from the centre, more than
    # R + d_safe = 30 m, at every step of the band. The paper pays 100 on leaving the band.
    m = fmap((50.0, 300.0), (950.0, 300.0), static=[(495.0, 350.0, 20.0)])
    assert _rp(m, 70, "paper")[0] == [0.0] * 49 + [100.0] + [0.0] * 20
    assert _rp(m, 70, "aligned")[0] == [0.0] * 70


def test_aligned_pays_for_a_threat_across_the_route():
    # Target (950, 580): at x = 450 the line from (450, 300) to the target passes
    # |45 * 280 - 50 * 500| / hypot(500, 280) = 21.6 m < 30 m from the centre: engaged, paid at step 50.
    m = fmap((50.0, 300.0), (950.0, 580.0), static=[(495.0, 350.0, 20.0)])
    assert _rp(m, 70, "aligned")[0] == [0.0] * 49 + [100.0] + [0.0] * 20


def test_aligned_forfeits_the_bonuses_in_a_collision():
    # As above, then a threat (705, 300) R 10 is entered during step 65 (x 690 -> 700): the paper
    # pays -50, the aligned reward -50 - 100 (the bonus of step 50 taken back).
    m = fmap((50.0, 300.0), (950.0, 580.0), static=[(495.0, 350.0, 20.0), (705.0, 300.0, 10.0)])
    for mode, last in (("paper", -50.0), ("aligned", -150.0)):
        rp, _, events = _rp(m, 80, mode)
        assert events[-1] == "collision" and len(rp) == 65
        assert rp == [0.0] * 49 + [100.0] + [0.0] * 14 + [last]


def test_timeout_forfeits_takes_the_bonuses_back_when_time_runs_out():
    # The paper pays 100 at step 50 for the threat left behind; with timeout_forfeits a timeout at
    # step 70 takes it back (R_p -100 on the last step), so the episode's R_p sums to 0. Without
    # it, or when the flight ends otherwise, nothing changes.
    m = fmap((50.0, 300.0), (950.0, 300.0), static=[(495.0, 350.0, 20.0)])
    for forfeits, last in ((False, 0.0), (True, -100.0)):
        rp, _, events = _rp(m, 80, "paper", max_steps=70, timeout_forfeits=forfeits)
        assert events[-1] == "timeout" and len(rp) == 70
        assert rp == [0.0] * 49 + [100.0] + [0.0] * 19 + [last]
        assert sum(rp) == (0.0 if forfeits else 100.0)
    # A flight that arrives keeps its bonus: the target 700 m ahead, reached within 70 steps.
    near = fmap((50.0, 300.0), (750.0, 300.0), static=[(495.0, 350.0, 20.0)])
    rp, _, events = _rp(near, 120, "paper", max_steps=120, timeout_forfeits=True)
    assert events[-1] == "arrival" and sum(rp) == 100.0
    with pytest.raises(UserError, match=r"reward\.timeout_forfeits: expected true or false"):
        ManeuverEnv(m, reward={"timeout_forfeits": "yes"})


def test_aligned_r_safe_is_continuous():
    # Nothing seen: paper +1, aligned 0. When a ray first sees the threat (495, 350) R 20 the
    # paper's R_safe drops by 1 more than the aligned one.
    m = fmap((50.0, 300.0), (950.0, 300.0), static=[(495.0, 350.0, 20.0)])
    _, paper, _ = _rp(m, 60, "paper")
    _, aligned, _ = _rp(m, 60, "aligned")
    assert paper[0] == 1.0 and aligned[0] == 0.0
    np.testing.assert_allclose(np.array(paper) - np.array(aligned), [1.0 if p >= 1.0 else 0.0 for p in paper],
                               atol=1e-6)
    # The one jump left is geometric: a ray first meeting a circle off-tangent reads less than L.
    jump_paper, jump_aligned = max(abs(np.diff(paper))), max(abs(np.diff(aligned)))
    assert jump_paper == pytest.approx(jump_aligned + 1.0) and jump_aligned < 0.25


# ---------------------------------------------------------------------------------------------
# The shield.


class Straight:
    def __call__(self, obs):
        return np.zeros((len(obs), 2))


def _fly(env, ctl, n=200):
    obs = env.reset(seed=0)[0]
    events = []
    for _ in range(n):
        obs, _, term, trunc, info = env.step(ctl(obs[None, :])[0])
        events.append(info["event"])
        if term or trunc:
            break
    return events


@pytest.mark.parametrize("recover", [False, True])
def test_shield_keeps_a_straight_flyer_off_the_wall_and_out_of_a_threat(recover):
    settings = ShieldConfig(recover=recover)
    wall = fmap((500.0, 300.0), (100.0, 100.0), heading_deg=0.0, speed=15.0)
    env = ManeuverEnv(wall)
    assert _fly(env, Straight())[-1] == "out_of_bounds"
    shield = Shield(Straight(), env, settings)
    assert _fly(env, shield)[-1] != "out_of_bounds" and shield.interventions > 0
    threat = fmap((100.0, 300.0), (900.0, 300.0), speed=10.0, static=[(400.0, 300.0, 60.0)])
    env = ManeuverEnv(threat)
    assert _fly(env, Straight())[-1] == "collision"
    assert "collision" not in _fly(env, Shield(Straight(), env, settings))


class Wobbly:
    """Seeded random commands, biased to turn left: a controller that often needs the shield."""

    def __init__(self):
        self.rng = np.random.default_rng(3)

    def __call__(self, obs):
        return np.clip(self.rng.normal([0.3, 0.4], 0.6, size=(len(obs), 2)), -1, 1)


def _busy_map():
    return fmap((150.0, 150.0), (850.0, 450.0), speed=12.0, static=[(400.0, 250.0, 70.0), (650.0, 420.0, 60.0)],
                moving=[(500.0, 500.0, 40.0, 90.0, 6.0)])


def test_the_shield_checks_the_grid_only_on_a_veto_and_decides_the_same():
    """Looking ahead the controller's action first is a shortcut: flying the whole grid at every
    decision (as the shield once did) picks the same actions, so the flights are identical."""
    actions = {}
    for always, recover in ((False, False), (True, False), (False, True), (True, True)):
        env = ManeuverEnv(_busy_map())
        shield = Shield(Wobbly(), env, ShieldConfig(recover=recover))
        shield.grid_always = always
        obs = env.reset(seed=0)[0]
        actions[always, recover] = []
        for _ in range(150):
            a = shield(obs[None, :])
            actions[always, recover].append(a.copy())
            obs, _, term, trunc, _ = env.step(a[0])
            if term or trunc:
                break
        assert shield.interventions > 5
    for recover in (False, True):
        np.testing.assert_array_equal(np.concatenate(actions[False, recover]), np.concatenate(actions[True, recover]))


def test_the_recovery_check_vetoes_only_what_holding_vetoes():
    """An action safe when held for the look-ahead is safe with a recovery too (holding it on is
    one of the recoveries), so in every state the recovery check vetoes a subset of what the hold
    check vetoes; here strictly fewer."""
    env = ManeuverEnv(_busy_map())
    hold = Shield(Wobbly(), env, ShieldConfig(recover=False))
    recover = Shield(Wobbly(), env, ShieldConfig(recover=True))
    obs = env.reset(seed=0)[0]
    for _ in range(150):
        before = (hold.interventions, recover.interventions)
        a = hold(obs[None, :])
        recover(obs[None, :])
        vetoed = (hold.interventions > before[0], recover.interventions > before[1])
        assert vetoed[0] or not vetoed[1]
        obs, _, term, trunc, _ = env.step(a[0])
        if term or trunc:
            break
    assert 0 < recover.interventions < hold.interventions


def test_shield_leaves_safe_actions_alone():
    env = ManeuverEnv(fmap((100.0, 300.0), (900.0, 300.0), static=[(500.0, 500.0, 40.0)]))
    shield = Shield(Straight(), env)
    events = _fly(env, shield)
    assert events[-1] == "arrival" and shield.interventions == 0 and shield.decisions == len(events)


def _polygon_map(start, target, polygons, speed=10.0):
    from hppo_uav.world.scenario import PolygonThreat

    return FixedMap(start_xy_m=start, target_xy_m=target, speed_mps=speed, name="shield-polygons",
                    polygon_threats=tuple(PolygonThreat(tuple(map(tuple, shell))) for shell in polygons))


def test_the_shield_sees_polygon_zones_within_range_and_keeps_out_of_them():
    """A straight flight into a thin polygon wall collides; behind the shield it does not. The shield
    knows the polygons whose nearest edge is within the detection range (shapely's distance is the
    oracle), packed into its look-ahead's first slots, and none beyond."""
    from shapely.geometry import Polygon

    wall = [(400.0, 150.0), (402.0, 150.0), (402.0, 450.0), (400.0, 450.0)]
    env = ManeuverEnv(_polygon_map((100.0, 300.0), (900.0, 300.0), [wall]))
    assert _fly(env, Straight())[-1] == "collision"
    shield = Shield(Straight(), env)
    events = _fly(env, shield, 300)
    assert "collision" not in events and shield.interventions > 0

    squares = [[(x, y), (x + 40.0, y), (x + 40.0, y + 40.0), (x, y + 40.0)]
               for x, y in ((250.0, 280.0), (120.0, 480.0), (700.0, 100.0), (20.0, 20.0), (310.0, 60.0),
                            (305.0, 280.0))]
    env = ManeuverEnv(_polygon_map((100.0, 300.0), (900.0, 300.0), squares))
    # The last square's nearest edge is 205 m away, beyond range, though its enclosing circle (centre
    # 225 m away, radius 28 m) comes within it: a filter on circles would wrongly let it in.
    rng = env.config.detection_range_m
    assert Polygon(squares[-1]).distance(Point(100.0, 300.0)) > rng > 225.0 - 20.0 * np.sqrt(2.0)
    env.reset(seed=0)
    shield = Shield(Straight(), env)
    shield(np.zeros((1, 14), np.float32))
    seen = [sq for sq in squares if Polygon(sq).distance(Point(100.0, 300.0)) < env.config.detection_range_m]
    assert 0 < len(seen) < len(squares)
    start = shield.judge._start
    packed = [start.poly_edges[0, start.poly_first[0, q]:start.poly_first[0, q + 1], :2]
              for q in range(start.poly_bound.shape[1]) if start.poly_bound[0, q, 2] > 0]
    assert len(packed) == len(seen)
    for edges, sq in zip(packed, seen, strict=True):
        np.testing.assert_allclose(np.sort(edges, axis=0), np.sort(np.array(sq), axis=0))


@pytest.mark.parametrize("preset", ["paper-15", "clutter-12"])
def test_the_batch_shield_decides_each_env_as_the_one_env_shield_does(preset):
    """The batch judge reads env i of the world (its circles, and its polygons on clutter-12): on
    every step of a batch, each env's decision (the action flown, replaced or not) is the one a
    batch of one holding a copy of that env's state makes for the same action."""
    from hppo_uav.controllers.shield import BatchShield

    batch = ManeuverVectorEnv(6, preset)
    one = ManeuverVectorEnv(1, preset)
    batch.reset(seed=5)
    one.reset(seed=0)
    judge, single = BatchShield(batch), BatchShield(one)
    rng = np.random.default_rng(0)
    replaced = 0
    for _ in range(60):
        actions = rng.uniform(-1.0, 1.0, size=(6, 2))
        flown = judge(actions)
        for i in range(6):
            for name, array in batch.state._asdict().items():
                getattr(one.state, name)[0] = array[i]
            np.testing.assert_array_equal(single(actions[i:i + 1])[0], flown[i])
            assert single.replaced[0] == judge.replaced[i]
            assert judge.replaced[i] or np.array_equal(flown[i], actions[i])
        replaced += int(judge.replaced.sum())
        batch.step(flown)
    assert replaced > 10 and judge.interventions == replaced and judge.decisions == 360
    with pytest.raises(UserError, match="one action per env"):
        judge(np.zeros((2, 2)))


def test_training_behind_the_shield_replaces_vetoed_actions_and_pays_the_penalty(tmp_path):
    """A straight flight toward the border leaves the arena; the same commands through the
    training engine behind the shield are replaced in time, and each replaced step's reward carries
    the penalty."""
    from hppo_uav.learners.train import TrainConfig, Trainer
    from hppo_uav.world.scenario import save_scenario

    path = tmp_path / "wall.yaml"
    save_scenario(fmap((850.0, 300.0), (100.0, 100.0), heading_deg=0.0, speed=15.0), path)
    events = {}
    for shielded in (False, True):
        cfg = TrainConfig(algo="ppo", scenario=str(path), num_envs=2, num_steps=8, total_steps=16,
                          train_shield=shielded, shield_penalty=-1234.0)
        trainer = Trainer(cfg, tmp_path / f"run-{shielded}")
        events[shielded] = []
        for _ in range(40):
            _, _, reward, _, _, done, info = trainer._step_env(np.zeros((2, 2)))
            ended = info["final_info"]["event"][done] if done.any() else []
            events[shielded].extend(int(e) for e in ended)
            if shielded:
                np.testing.assert_array_equal(reward < -1000.0, trainer.shield.replaced)
        if shielded:
            assert trainer.shield.interventions > 0
    assert physics.EV_OUT_OF_BOUNDS in events[False]
    assert physics.EV_OUT_OF_BOUNDS not in events[True]
    # shield_ends: the first veto ends the episode there (terminated, the penalty its last reward),
    # and the env starts its next episode at once; the training statistics count it apart.
    cfg = TrainConfig(algo="ppo", scenario=str(path), num_envs=2, num_steps=8, total_steps=16, train_shield=True,
                      shield_penalty=-1234.0, shield_ends=True)
    trainer = Trainer(cfg, tmp_path / "run-ends")
    stats = trainer._new_stats()
    circling = np.array([[0.0, 0.0], [0.0, 1.0]])  # env 0 flies on to the border, env 1 turns hard
    flown = 0
    while not trainer.shield.replaced.any() and flown < 40:
        obs, final, reward, term, _, done, info = trainer._step_env(circling)
        trainer._episodes(stats, reward, done, info)
        flown += 1
    np.testing.assert_array_equal(term, [True, False])
    np.testing.assert_array_equal(trainer.shield.replaced, [True, False])
    assert reward[0] < -1000.0 < reward[1]
    np.testing.assert_array_equal(trainer.env.state.steps, [0, flown])  # env 0 starts again, env 1 flies on
    assert not np.array_equal(obs[0], final[0]) and np.array_equal(obs[1], final[1])
    assert trainer.ep_return[0] == 0.0 and trainer.ep_length[0] == 0 and trainer.ep_length[1] == flown
    assert stats["events"]["shield_end"] == 1 and sum(stats["events"].values()) == 1 and len(stats["returns"]) == 1
    with pytest.raises(UserError, match="train_shield"):
        TrainConfig(algo="ppo", env_id="Pendulum-v1", train_shield=True).check()
    with pytest.raises(UserError, match="shield_ends needs train_shield"):
        TrainConfig(algo="ppo", shield_ends=True).check()
    with pytest.raises(UserError, match="built for flat PPO"):
        TrainConfig(algo="hppo", train_shield=True).check()


def test_shield_settings_are_checked():
    with pytest.raises(UserError, match="horizon_steps"):
        ShieldConfig(horizon_steps=0)
    with pytest.raises(UserError, match="margin_m"):
        ShieldConfig(margin_m=float("nan"))


def test_the_planner_plans_alike_whatever_the_observation():
    from hppo_uav.controllers.planner import Planner

    m = fmap((60.0, 300.0), (940.0, 320.0), static=[(500.0, 300.0, 120.0)], moving=[(300.0, 100.0, 30.0, 0.0, 5.0)])
    plans = []
    for cfg in (WorldConfig(), WorldConfig.variant("rich")):
        env = ManeuverEnv(m, config=cfg)
        env.reset(seed=0)
        plans.append(Planner(cfg, (1000.0, 600.0)).plan_env(env))
    assert plans[0].status == "solved"
    np.testing.assert_array_equal(plans[0].actions, plans[1].actions)


def test_arena_argument_is_used():
    # A small arena: the border rays measure its own walls.
    env = ManeuverEnv(fmap((50.0, 50.0), (250.0, 250.0), heading_deg=90.0, arena=Arena(length_m=300.0, width_m=300.0)),
                      border_rays=True, n_rays=4)
    obs, _ = env.reset(seed=0)
    # rays at 90, 180, -90, 0 deg of the world: +y 250 m (capped), -x 50 m, -y 50 m, +x 250 m (capped)
    assert obs[env.config.observation_layout()["border_rays"]] == pytest.approx([1.0, 0.25, 0.25, 1.0], **F32)


# ---------------------------------------------------------------------------------------------
# evaluate --shield, --split, --reward.


def _evaluate_json(capsys, *args):
    import json

    from hppo_uav.cli import main

    assert main(["evaluate", "paper-5", "--episodes", "4", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_evaluate_scores_the_same_flights_with_either_reward(capsys):
    paper = _evaluate_json(capsys, "--split", "validation")
    aligned = _evaluate_json(capsys, "--split", "validation", "--reward", "aligned")
    assert paper["split"] == "validation" and paper["validation_seeds"] == [0, 3]
    assert paper["per_episode"]["event"] == aligned["per_episode"]["event"]
    assert paper["per_episode"]["length_m"] == aligned["per_episode"]["length_m"]
    assert (paper["reward_mode"], aligned["reward_mode"]) == ("paper", "aligned")
    assert paper["mean_return"] != aligned["mean_return"]
    test = _evaluate_json(capsys)
    assert test["test_seeds"] == [0, 3] and test["per_episode"]["length_m"] != paper["per_episode"]["length_m"]


def test_evaluate_behind_the_shield_reports_its_interventions(capsys):
    out = _evaluate_json(capsys, "--shield", "--shield-steps", "3", "--shield-check", "recover")
    assert out["shield"]["horizon_steps"] == 3 and out["shield"]["check"] == "recover"
    assert out["shield"]["decisions"] == sum(out["per_episode"]["time_s"])
    assert 0 <= out["shield"]["interventions"] <= out["shield"]["decisions"]


@pytest.mark.parametrize("args, fragment", [
    (["--shield-steps", "3"], "--shield-steps, --shield-margin and --shield-check need --shield"),
    (["--shield-check", "recover"], "--shield-steps, --shield-margin and --shield-check need --shield"),
    (["--shield", "--shield-steps", "0"], "--shield-steps must be >= 1"),
    (["--shield", "--shield-margin", "-1"], "--shield-margin must be >= 0"),
    (["--shield", "--sweep", "wind_mps=0,2"], "--shield works with a plain evaluation"),
    (["--split", "validation", "--replay", "pages"], "use the test scenarios"),
])
def test_evaluate_bad_shield_or_split_is_one_line_exit_2(capsys, tmp_path, monkeypatch, args, fragment):
    from hppo_uav.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "paper-5", "--episodes", "2", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# Frame stacking.


def test_a_stack_holds_the_last_frames_newest_first_and_the_first_frame_at_a_start():
    plain = ManeuverVectorEnv(3, "paper-15", seed=9)
    stacked = ManeuverVectorEnv(3, "paper-15", seed=9, frame_stack=3)
    d = plain.config.frame_size()
    assert stacked.single_observation_space.shape == (3 * d,)
    history = [plain.reset()[0]]
    obs = stacked.reset()[0]
    np.testing.assert_array_equal(obs, np.tile(history[0], 3))
    rng = np.random.default_rng(1)
    start = [0, 0, 0]  # where each env's episode began in history
    done = np.zeros(3, bool)
    for _ in range(120):
        a = rng.uniform(-1, 1, (3, 2))
        frame, _, term, trunc, _ = plain.step(a)
        obs, *_ = stacked.step(a)
        history.append(frame)
        for i in range(3):
            if done[i]:  # NEXT_STEP autoreset: this step only reset env i, its frame is a first one
                start[i] = len(history) - 1
            past = [history[max(start[i], len(history) - 1 - back)][i] for back in range(3)]
            np.testing.assert_array_equal(obs[i], np.concatenate(past))
        done = term | trunc
    assert max(start) > 0


def test_a_stacked_env_resumes_exactly():
    env = ManeuverVectorEnv(2, "paper-5", seed=2, frame_stack=2)
    env.reset()
    for _ in range(5):
        env.step(np.full((2, 2), 0.3))
    arrays, rngs = env.get_state()
    assert "frames" in arrays
    again = ManeuverVectorEnv(2, "paper-5", seed=99, frame_stack=2)
    again.set_state(arrays, rngs)
    a, *_ = env.step(np.full((2, 2), -0.2))
    b, *_ = again.step(np.full((2, 2), -0.2))
    np.testing.assert_array_equal(a, b)
