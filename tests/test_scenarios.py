"""Scenarios: generated layouts are solvable (shapely as the oracle), YAML round trips, and
malformed files are refused with a one-line error that names the field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

import hppo_uav
from hppo_uav import ManeuverVectorEnv
from hppo_uav.errors import UserError
from hppo_uav.world.scenario import (
    PRESETS,
    Arena,
    FixedMap,
    GeneratorSpec,
    Threat,
    load_scenario,
    map_is_solvable,
    rejection_stats,
    sample_map,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

LAYOUTS_PER_PRESET = 150
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
QUAD = 64
CIRCUMSCRIBE = 1.0 / math.cos(math.pi / (4 * QUAD))  # a 4*QUAD-gon with this factor contains the disc


def _threats(m: FixedMap):
    return list(m.static_threats) + list(m.moving_threats)


def free_space(m: FixedMap, inflate):
    """Arena minus every threat disc of radius inflate(R) (polygons that contain the discs)."""
    arena = box(0.0, 0.0, m.arena.length_m, m.arena.width_m)
    th = _threats(m)
    if not th:
        return arena
    radii = np.array([inflate(t.radius_m) for t in th]) * CIRCUMSCRIBE
    discs = shapely.buffer(shapely.points([(t.x_m, t.y_m) for t in th]), radii, quad_segs=QUAD)
    return arena.difference(shapely.union_all(discs))


def _piece_of(free, xy):
    """The connected polygon of free space holding point xy (None when xy is not free)."""
    p = Point(xy)
    for poly in getattr(free, "geoms", [free]):
        if poly.distance(p) < 1e-9:
            return poly
    return None


def connected(free, a, b) -> bool:
    pa, pb = _piece_of(free, a), _piece_of(free, b)
    return pa is not None and pb is not None and pa.equals(pb)


def guaranteed(spec_margin, cell):
    """The clearance a 4-connected chain of free cell centres keeps (docs/scenarios.md): the
    polyline between centres one cell apart sags at most cell^2 / (8 (R + margin)) into the disc."""
    return lambda r: r + spec_margin - cell**2 / (8.0 * (r + spec_margin)) - 1e-6


# The paper's random family; the structured ones and the mixture: tests/test_layout_families.py.
@pytest.mark.parametrize("preset", ["clutter-12", "clutter-24", "paper-10", "paper-15", "paper-5"])
def test_generated_layouts_are_solvable(preset, oracle_cases):
    spec = PRESETS[preset]
    (sx0, sx1), (sy0, sy1) = spec.start_box_m
    (tx0, tx1), (ty0, ty1) = spec.target_box_m
    inflate = guaranteed(spec.path_margin_m, spec.grid_cell_m)
    for seed in range(LAYOUTS_PER_PRESET):
        m = sample_map(spec, seed)
        assert len(m.static_threats) == spec.n_static and len(m.moving_threats) == spec.n_moving
        sx, sy = m.start_xy_m
        tx, ty = m.target_xy_m
        assert sx0 <= sx <= sx1 and sy0 <= sy <= sy1
        assert tx0 <= tx <= tx1 and ty0 <= ty <= ty1
        assert math.radians(m.heading_deg) == pytest.approx(math.atan2(ty - sy, tx - sx), abs=1e-9)
        for t in m.static_threats:
            assert t.vx_mps == 0.0 and t.vy_mps == 0.0
        for t in m.moving_threats:
            assert math.hypot(t.vx_mps, t.vy_mps) == pytest.approx(spec.threat_speed_mps)
        for t in _threats(m):
            lo, hi = spec.radius_range_m
            assert lo <= t.radius_m <= hi
            assert 0 <= t.x_m <= spec.arena.length_m and 0 <= t.y_m <= spec.arena.width_m
            # clearance of start and target, with shapely's distance as the oracle
            disc_edge = Point(t.x_m, t.y_m)
            assert disc_edge.distance(Point(m.start_xy_m)) - t.radius_m >= spec.start_clearance_m - 1e-9
            assert disc_edge.distance(Point(m.target_xy_m)) - t.radius_m >= spec.target_clearance_m - 1e-9
        free = free_space(m, inflate)
        assert connected(free, m.start_xy_m, m.target_xy_m), f"{preset} seed {seed}: no free path"
        assert map_is_solvable(m, spec.path_margin_m, spec.grid_cell_m)
    oracle_cases[f"generated layouts vs shapely ({preset})"] += LAYOUTS_PER_PRESET


def test_sample_map_is_the_envs_first_layout():
    for preset, seed in (("paper-5", 0), ("paper-15", 42)):
        m = sample_map(PRESETS[preset], seed)
        env = ManeuverVectorEnv(1, preset, seed=seed)
        env.reset()
        np.testing.assert_array_equal(env.pos[0], m.start_xy_m)
        np.testing.assert_array_equal(env.target[0], m.target_xy_m)
        th = _threats(m)
        np.testing.assert_array_equal(env.threat_pos[0], [[t.x_m, t.y_m] for t in th])
        np.testing.assert_array_equal(env.threat_radius[0], [t.radius_m for t in th])
        np.testing.assert_array_equal(env.threat_vel[0], [[t.vx_mps, t.vy_mps] for t in th])
        # and the frozen map replays it
        fixed = ManeuverVectorEnv(1, m)
        np.testing.assert_allclose(fixed.reset()[0], env.reset(seed=seed)[0], atol=1e-6)


def _wall(gap=None):
    """Circles of radius 25 along x = 500, 40 m apart, across the arena; gap=(lo, hi) leaves the
    band lo < y < hi free (edges of the neighbouring circles exactly at lo and hi)."""
    if gap is None:
        ys = list(np.arange(0.0, 601.0, 40.0))
    else:
        lo, hi = gap
        ys = [*np.arange(lo - 25.0, -1.0, -40.0), *np.arange(hi + 25.0, 601.0, 40.0)]
    threats = tuple(Threat(500.0, float(y), 25.0) for y in ys)
    return FixedMap((50.0, 300.0), (950.0, 300.0), static_threats=threats, name="wall")


def test_a_wall_of_circles_is_unsolvable():
    m = _wall()
    assert not map_is_solvable(m)
    assert not connected(free_space(m, lambda r: r + 10.0), m.start_xy_m, m.target_xy_m)
    # Even without any margin the wall is closed (neighbours overlap by 10 m).
    assert not map_is_solvable(m, margin_m=0.0)


def test_a_wall_with_a_gap_is_solvable():
    m = _wall(gap=(260.0, 340.0))
    assert map_is_solvable(m)
    assert connected(free_space(m, lambda r: r + 10.0), m.start_xy_m, m.target_xy_m)
    # A gap narrower than twice the margin is closed again, for shapely and for the path check.
    narrow = _wall(gap=(293.0, 308.0))
    assert not connected(free_space(narrow, lambda r: r + 10.0), narrow.start_xy_m, narrow.target_xy_m)
    assert not map_is_solvable(narrow, margin_m=10.0)
    assert map_is_solvable(narrow, margin_m=0.0, cell_m=2.0)


@pytest.mark.parametrize("width", [600.0, 601.0, 601.5, 650.0])
def test_path_check_stays_inside_the_arena(width):
    """A wall whose inflated discs reach y = 602 closes an arena up to 602 m wide, whether or not
    the width is a multiple of the 10 m cell (no path through cells outside the arena); 650 m
    leaves a 48 m strip open."""
    ys = [*np.arange(0.0, 572.1, 26.0), 572.0]
    wall = tuple(Threat(500.0, float(y), 20.0) for y in ys)
    m = FixedMap((50.0, 300.0), (950.0, 300.0), static_threats=wall, arena=Arena(1000.0, width))
    shapely_says = connected(free_space(m, lambda r: r + 10.0), m.start_xy_m, m.target_xy_m)
    assert shapely_says is (width > 602.0)
    assert map_is_solvable(m, margin_m=10.0, cell_m=10.0) is (width > 602.0)


def test_a_threat_on_the_start_is_unsolvable():
    m = FixedMap((100.0, 100.0), (900.0, 500.0), static_threats=(Threat(105.0, 100.0, 50.0),))
    assert not map_is_solvable(m)
    near = FixedMap((100.0, 100.0), (900.0, 500.0), static_threats=(Threat(155.0, 100.0, 50.0),))
    assert not map_is_solvable(near, margin_m=10.0)  # 5 m from the edge: inside the margin
    assert map_is_solvable(near, margin_m=2.0)


def test_path_check_agrees_with_shapely_on_random_maps(oracle_cases):
    """Random maps of big circles. Sound: a path found means shapely's free space (inflated by the
    guaranteed clearance) joins start and target. Complete: when shapely's free space inflated by
    margin + cell/sqrt(2) joins them, the grid must find a path."""
    rng = np.random.default_rng(8)
    margin, cell = 10.0, 10.0
    strict = guaranteed(margin, cell)
    n_checked = n_true = n_false = n_grey = 0
    for _ in range(250):
        k = int(rng.integers(6, 16))
        xy = rng.uniform([100, 0], [900, 600], size=(k, 2))
        r = rng.uniform(30, 150, k)
        th = tuple(Threat(float(x), float(y), float(rr)) for (x, y), rr in zip(xy, r, strict=True))
        start = (float(rng.uniform(0, 60)), float(rng.uniform(0, 600)))
        target = (float(rng.uniform(940, 1000)), float(rng.uniform(0, 600)))
        m = FixedMap(start, target, static_threats=th)
        got = map_is_solvable(m, margin, cell)
        sound = connected(free_space(m, strict), start, target)
        wide = connected(free_space(m, lambda rr: rr + margin + cell / math.sqrt(2) + 1e-6), start, target)
        if got:
            assert sound, f"path reported for a map shapely calls blocked: {m}"
            n_true += 1
        else:
            assert not wide, f"no path reported though shapely finds a wide one: {m}"
            n_false += 1
        n_grey += int(sound and not wide)
        n_checked += 1
    assert n_true > 20 and n_false > 20
    oracle_cases["map_is_solvable vs shapely (random maps)"] += n_checked
    oracle_cases["(info) random maps in the grey band"] += n_grey


def test_rejection_stats():
    st = rejection_stats(PRESETS["paper-15"], 30, seed=0)
    assert st["scenarios"] == 30 and st["draws"] >= 30
    assert 0.0 <= st["rejected_share"] < 1.0
    assert st["rejected_share"] == pytest.approx((st["draws"] - 30) / st["draws"])
    assert st["threat_redraws_per_scenario"] >= 0.0


# ---------------------------------------------------------------------------------------------
# YAML round trips.


FIXED = FixedMap(
    start_xy_m=(12.5, 250.25),
    target_xy_m=(960.0, 555.5),
    heading_deg=-37.5,
    speed_mps=7.25,
    static_threats=(Threat(400.0, 180.0, 140.0), Threat(800.125, 300.0, 60.5)),
    moving_threats=(Threat(470.0, 380.0, 40.0, 0.0, -2.0), Threat(700.0, 520.0, 30.0, 1.5, -1.25)),
    arena=Arena(1000.0, 600.0),
    name="round-trip-map",
)

GENERATOR = GeneratorSpec(
    n_static=9, n_moving=4, radius_range_m=(15.0, 90.0), threat_speed_mps=3.5,
    start_box_m=((0.0, 80.0), (10.0, 200.0)), target_box_m=((850.0, 1100.0), (450.0, 700.0)),
    start_clearance_m=40.0, target_clearance_m=35.0, heading_jitter_deg=12.0, path_margin_m=8.0,
    grid_cell_m=5.0, max_threat_redraws=150, max_draws=5000, verified=True, arena=Arena(1200.0, 700.0),
    name="round-trip-generator",
)


@pytest.mark.parametrize("scenario", [FIXED, GENERATOR,
                                      FixedMap((1.0, 2.0), (300.0, 400.0), name="bare")],
                         ids=["map", "generator", "bare-map"])
def test_yaml_round_trip(scenario, tmp_path):
    path = tmp_path / "s.yaml"
    save_scenario(scenario, path)
    back = load_scenario(str(path))
    assert type(back) is type(scenario)
    assert back == scenario
    assert scenario_from_dict(scenario_to_dict(scenario)) == scenario
    assert load_scenario(path) == scenario  # a Path works as well as a str


def test_generator_round_trip_differs_from_defaults():
    assert GENERATOR != GeneratorSpec()  # the values above are all non-default
    d = scenario_to_dict(GENERATOR)
    base = scenario_to_dict(GeneratorSpec())
    assert all(d[k] != base[k] for k in d if k not in ("kind",))


def _shipped():
    return sorted(SCENARIO_DIR.glob("*.y*ml")) if SCENARIO_DIR.is_dir() else []


@pytest.mark.parametrize("path", _shipped() or [None], ids=lambda p: p.name if p else "none")
def test_shipped_scenarios(path, tmp_path):
    if path is None:
        pytest.skip("no example files under scenarios/")
    s = load_scenario(str(path))
    assert s.name
    save_scenario(s, tmp_path / path.name)
    assert load_scenario(str(tmp_path / path.name)) == s
    if isinstance(s, FixedMap):
        for t in _threats(s):
            assert Point(t.x_m, t.y_m).distance(Point(s.start_xy_m)) > t.radius_m
            assert Point(t.x_m, t.y_m).distance(Point(s.target_xy_m)) > t.radius_m
        assert map_is_solvable(s)
        assert connected(free_space(s, guaranteed(10.0, 10.0)), s.start_xy_m, s.target_xy_m)
    else:
        m = sample_map(s, 0)
        assert connected(free_space(m, guaranteed(s.path_margin_m, s.grid_cell_m)),
                          m.start_xy_m, m.target_xy_m)
    env = ManeuverVectorEnv(2, str(path), seed=0)
    obs, _ = env.reset()
    assert env.observation_space.contains(obs)


# ---------------------------------------------------------------------------------------------
# Malformed files.


GOOD_MAP = """\
kind: map
start: {x_m: 30, y_m: 150}
target: {x_m: 950, y_m: 550}
static_threats:
  - {x_m: 400, y_m: 180, radius_m: 140}
"""

MALFORMED = {
    "missing-target": ("kind: map\nstart: {x_m: 30, y_m: 150}\n", "target"),
    "radius-negative": (GOOD_MAP.replace("radius_m: 140", "radius_m: -5"), "static_threats[0].radius_m"),
    "radius-text": (GOOD_MAP.replace("radius_m: 140", "radius_m: abc"), "static_threats[0].radius_m"),
    "unknown-field": (GOOD_MAP + "colour: red\n", "colour"),
    "unknown-nested-field": (GOOD_MAP.replace("y_m: 150}", "y_m: 150, z_m: 3}"), "start.z_m"),
    "not-a-mapping": ("- kind: map\n- start: 1\n", "mapping"),
    "start-not-a-mapping": (GOOD_MAP.replace("start: {x_m: 30, y_m: 150}", "start: [30, 150]"), "start"),
    "invalid-yaml": ("kind: map\nstart: {x_m: 30, y_m: 150\ntarget: [\n", "YAML"),
    "kind-missing": (GOOD_MAP.replace("kind: map\n", ""), "kind"),
    "kind-wrong": (GOOD_MAP.replace("kind: map", "kind: maze"), "kind"),
    "threat-covers-start": (GOOD_MAP.replace("{x_m: 400, y_m: 180, radius_m: 140}",
                                             "{x_m: 60, y_m: 150, radius_m: 40}"), "static_threats[0]"),
    "moving-threat-covers-target": (GOOD_MAP + "moving_threats:\n  - {x_m: 940, y_m: 540, radius_m: 30}\n",
                                    "moving_threats[0]"),
    "start-outside-arena": (GOOD_MAP.replace("x_m: 30", "x_m: 1030"), "start.x_m"),
    "interval-low-above-high": ("kind: generator\nradius_m: [100, 10]\n", "radius_m"),
    "box-interval-low-above-high": ("kind: generator\nstart_box: {x_m: [60, 0]}\n", "start_box.x_m"),
    "count-not-integer": ("kind: generator\nstatic_threats: 2.5\n", "static_threats"),
    "empty-file": ("", "mapping"),
    # Names that carry a line break must not break the one-line message.
    "unknown-field-with-newline": (GOOD_MAP + '"col\\nour": red\n', "col"),
    "kind-with-newline": (GOOD_MAP.replace("kind: map", 'kind: "ma\\np"'), "kind"),
}
LOOSE = {"not-a-mapping", "empty-file", "invalid-yaml", "unknown-field-with-newline"}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_files_are_refused(name, tmp_path):
    text, field = MALFORMED[name]
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    with pytest.raises(UserError) as err:
        load_scenario(str(path))
    msg = str(err.value)
    assert field in msg, msg
    assert str(path) in msg, msg  # names the file
    assert "\n" not in msg and msg.strip() == msg
    if name not in LOOSE:
        # the field is named as a field, followed by what is wrong with it
        assert f"{field}:" in msg, msg


def test_good_map_is_accepted(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD_MAP)
    m = load_scenario(str(path))
    assert isinstance(m, FixedMap) and m.name == "good" and m.static_threats == (Threat(400.0, 180.0, 140.0),)


def test_unknown_scenario_name_and_missing_file(tmp_path):
    with pytest.raises(UserError, match="paper-99"):
        load_scenario("paper-99")
    with pytest.raises(UserError, match="no such file"):
        load_scenario(str(tmp_path / "absent.yaml"))
    with pytest.raises(UserError):
        ManeuverVectorEnv(1, str(tmp_path / "absent.yaml"))


def test_layouts_that_outgrow_their_block_of_numbers(monkeypatch):
    """A draw that needs more uniforms than one block takes more from the same stream: the layout is
    still valid and still a function of the seed alone."""
    from hppo_uav.world import scenario as sc
    from hppo_uav.world.scenario import draw

    monkeypatch.setattr(draw, "LAYOUT_BLOCK", 16)  # far fewer than one paper-15 draw needs
    spec = sc.PRESETS["paper-15"]
    first = [sc.sample_map(spec, seed) for seed in range(5)]
    assert first == [sc.sample_map(spec, seed) for seed in range(5)]
    for m in first:
        assert m.n_threats == 15 and sc.map_is_solvable(m)
    env = hppo_uav.make_vec_env(6, spec, seed=0)
    env.reset()
    assert env.generator_stats[0] == 6
    single = hppo_uav.ManeuverEnv(spec)
    single.reset(seed=3)
    np.testing.assert_array_equal(single.batch.threat_radius[0], env.threat_radius[3])
