"""Polygon scenes: ``polygon_threats:`` in scenario files, the GeoJSON importer, polygon clutter.

The importer is checked on the bundled district (distances against pyproj's geodesic on the
ellipsoid, an independent computation from the projection the importer uses) and on malformed
files: each refused with one line, exit code 2 and nothing written.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyproj
import pytest
import shapely
import yaml
from shapely.geometry import Point, Polygon

from hppo_uav.cli import main
from hppo_uav.errors import UserError
from hppo_uav.world.scenario import (
    PRESETS,
    load_scenario,
    map_is_solvable,
    rejection_stats,
    sample_map,
    save_scenario,
    scenario_from_dict,
)

ROOT = Path(__file__).resolve().parents[1]
DISTRICT = ROOT / "scenarios" / "district.geojson"


def refused(argv, capsys, fragment: str, where: Path) -> None:
    before = sorted(p.name for p in where.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hppo-uav: error:") and err.count("\n") == 1, err
    assert fragment in err, err
    assert sorted(p.name for p in where.iterdir()) == before, "a refused command wrote a file"


def _map(polygons, **extra):
    return {"kind": "map", "start": {"x_m": 20, "y_m": 20}, "target": {"x_m": 900, "y_m": 500},
            "polygon_threats": polygons, **extra}


# -- scenario files --------------------------------------------------------------------------


def test_polygon_threats_are_normalised_and_round_trip(tmp_path):
    # a clockwise shell with a counter-clockwise hole, given closed: both re-oriented, closing vertex dropped
    shell = [[100, 100], [100, 300], [300, 300], [300, 100], [100, 100]]
    hole = [[150, 150], [250, 150], [250, 250], [150, 250]]
    m = scenario_from_dict(_map([{"shell": shell, "holes": [hole]}]))
    p = m.polygon_threats[0]
    assert len(p.shell) == 4 and shapely.LinearRing(p.shell).is_ccw
    assert not shapely.LinearRing(p.holes[0]).is_ccw
    save_scenario(m, tmp_path / "m.yaml")
    assert load_scenario(tmp_path / "m.yaml") == m
    assert map_is_solvable(m)


@pytest.mark.parametrize(("polygon", "fragment"), [
    ({"shell": [[100, 100], [300, 300], [300, 100], [100, 300]]}, "polygon_threats[0]: is not a valid polygon (Self"),
    ({"shell": [[100, 100], [200, 100]]}, "polygon_threats[0].shell: has 2 distinct vertices"),
    ({"shell": [[100, 100], [200, 100], ["a", 3]]}, "polygon_threats[0].shell[2]: must be a vertex"),
    ({"shell": [[100, 100], [200, 100], [200, 200]], "holes": [[[500, 500], [510, 500], [510, 510]]]},
     "polygon_threats[0]: is not a valid polygon (Hole lies outside shell"),
    ({"shell": [[0, 0], [100, 0], [100, 100], [0, 100]]}, "polygon_threats[0]: covers the start point"),
    ({"holes": []}, "polygon_threats[0].shell: is missing"),
    ({"shell": [[100, 100], [200, 100], [200, 200]], "height": 3}, "polygon_threats[0].height: is not a known field"),
])
def test_bad_polygon_threats_name_the_field(polygon, fragment):
    with pytest.raises(UserError) as err:
        scenario_from_dict(_map([polygon]))
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_a_generator_draws_circles_or_polygons():
    spec = scenario_from_dict({"kind": "generator", "polygons": 5})
    assert (spec.n_polygons, spec.n_static, spec.n_moving) == (5, 0, 0)
    with pytest.raises(UserError, match="circles or polygons, not both"):
        scenario_from_dict({"kind": "generator", "polygons": 5, "static_threats": 2})


def test_clutter_layouts_keep_clear_and_solvable(oracle_cases):
    """Generated clutter: valid polygons (shapely), the clearances kept, a path at the margin
    (checked with shapely: the free space, the arena less the buffered polygons, joins start and
    target in one piece)."""
    spec = PRESETS["clutter-24"]
    for seed in range(40):
        m = sample_map(spec, seed)
        assert m.n_polygons == spec.n_polygons
        polys = [Polygon(p.shell, p.holes) for p in m.polygon_threats]
        assert all(p.is_valid and shapely.LinearRing(p.exterior).is_ccw for p in polys)
        start, target = Point(m.start_xy_m), Point(m.target_xy_m)
        assert min(p.distance(start) for p in polys) >= spec.start_clearance_m - 1e-6
        assert min(p.distance(target) for p in polys) >= spec.target_clearance_m - 1e-6
        free = shapely.box(0, 0, m.arena.length_m, m.arena.width_m).difference(
            shapely.union_all(polys).buffer(spec.path_margin_m - 1.5))
        pieces = getattr(free, "geoms", [free])
        assert any(g.contains(start) and g.contains(target) for g in pieces), seed
        oracle_cases["clutter layout free space joins start and target (shapely)"] += 1
    stats = rejection_stats(spec, 50)
    assert stats["scenarios"] == 50


# -- GeoJSON import --------------------------------------------------------------------------


def test_the_district_imports_with_geodesic_distances(tmp_path, capsys):
    out = tmp_path / "district.yaml"
    assert main(["scenario", "import-geojson", str(DISTRICT), "--out", str(out)]) == 0
    m = load_scenario(out)
    doc = json.loads(DISTRICT.read_text())
    zones = [f for f in doc["features"] if f["geometry"]["type"] in ("Polygon", "MultiPolygon")]
    parts = sum(len(f["geometry"]["coordinates"]) if f["geometry"]["type"] == "MultiPolygon" else 1 for f in zones)
    assert m.n_polygons == parts
    assert sum(len(p.holes) for p in m.polygon_threats) == 1
    assert map_is_solvable(m)
    # the start-target distance and each shell's first edge against the geodesic on WGS84
    geod = pyproj.Geod(ellps="WGS84")
    pts = {f["properties"]["role"]: f["geometry"]["coordinates"] for f in doc["features"]
           if f["geometry"]["type"] == "Point"}
    _, _, want = geod.inv(*pts["start"], *pts["target"])
    assert abs(math.dist(m.start_xy_m, m.target_xy_m) - want) < 0.05
    lon_lat = [f["geometry"]["coordinates"][0] for f in zones if f["geometry"]["type"] == "Polygon"]
    shells = [p.shell for p in m.polygon_threats]
    for ring in lon_lat:
        _, _, want = geod.inv(*ring[0], *ring[1])
        lengths = [math.dist(s[j], s[(j + 1) % len(s)]) for s in shells for j in range(len(s))]
        assert min(abs(v - want) for v in lengths) < 0.05
    # bounding box plus the 50 m margin
    xs = [x for s in shells for x, _ in s] + [m.start_xy_m[0], m.target_xy_m[0]]
    assert min(xs) == pytest.approx(50.0, abs=1e-3) and max(xs) == pytest.approx(m.arena.length_m - 50.0, abs=1e-3)
    # a given arena: the features centred, zones cut at its border
    small = tmp_path / "small.yaml"
    assert main(["scenario", "import-geojson", str(DISTRICT), "--out", str(small), "--arena", "980,500"]) == 0
    cut = load_scenario(small)
    assert cut.arena.length_m == 980.0 and cut.n_polygons == m.n_polygons
    assert all(0 <= x <= 980 and 0 <= y <= 500 for p in cut.polygon_threats for x, y in p.shell)
    assert sum(Polygon(p.shell, p.holes).area for p in cut.polygon_threats) < sum(
        Polygon(p.shell, p.holes).area for p in m.polygon_threats)  # the zones at the border were cut
    capsys.readouterr()


def _district():
    return json.loads(DISTRICT.read_text())


def _broken(kind: str):
    doc = _district()
    zone = next(f for f in doc["features"] if f["geometry"]["type"] == "Polygon")
    ring = zone["geometry"]["coordinates"][0]
    if kind == "line":
        zone["geometry"] = {"type": "LineString", "coordinates": ring}
    elif kind == "open":
        ring.pop()
    elif kind == "bowtie":
        ring[1], ring[2] = ring[2], ring[1]
    elif kind == "lon":
        ring[1] = [190.0, ring[1][1]]
        ring[-1] = ring[0]
    elif kind == "lat":
        ring[1] = [ring[1][0], -91.0]
    elif kind == "no-target":
        doc["features"] = [f for f in doc["features"] if f["properties"].get("role") != "target"]
    elif kind == "role":
        next(f for f in doc["features"] if f["geometry"]["type"] == "Point")["properties"]["role"] = "waypoint"
    elif kind == "position":
        ring[2] = ["x", 3]
    elif kind == "collection":
        doc = {"type": "GeometryCollection", "geometries": []}
    elif kind == "covers":
        start = next(f for f in doc["features"] if f["properties"].get("role") == "start")
        lon, lat = start["geometry"]["coordinates"]
        d = 0.001
        zone["geometry"]["coordinates"] = [[[lon - d, lat - d], [lon + d, lat - d], [lon + d, lat + d],
                                            [lon - d, lat + d], [lon - d, lat - d]]]
    return doc


@pytest.mark.parametrize(("kind", "fragment"), [
    ("line", "geometry.type: must be Polygon, MultiPolygon or Point, got 'LineString'"),
    ("open", "the ring is open"),
    ("bowtie", "is not a valid polygon (Self-intersection"),
    ("lon", "longitude 190 lies outside [-180, 180]"),
    ("lat", "latitude -91 lies outside [-90, 90]"),
    ("no-target", "needs exactly one Point with role 'target', found 0"),
    ("role", "properties.role: a Point must have role 'start' or 'target', got 'waypoint'"),
    ("position", "must be a position [longitude, latitude]"),
    ("collection", "type: must be 'FeatureCollection' or 'Feature', got 'GeometryCollection'"),
    ("covers", "covers the start point"),
])
def test_malformed_geojson_is_refused_in_one_line(kind, fragment, tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    bad = src / "bad.geojson"
    bad.write_text(json.dumps(_broken(kind)))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    refused(["scenario", "import-geojson", str(bad), "--out", str(out_dir / "sub" / "m.yaml")], capsys, fragment,
            out_dir)


def test_importer_flags_and_unreadable_files(tmp_path, capsys):
    (tmp_path / "junk.geojson").write_text("{not json")
    refused(["scenario", "import-geojson", str(tmp_path / "junk.geojson"), "--out", str(tmp_path / "m.yaml")],
            capsys, "not valid JSON", tmp_path)
    refused(["scenario", "import-geojson", str(DISTRICT), "--out", str(tmp_path / "m.txt")], capsys,
            "must end in .yaml", tmp_path)
    refused(["scenario", "import-geojson", str(DISTRICT), "--out", str(tmp_path / "m.yaml"), "--arena", "10"],
            capsys, "--arena must be LENGTH,WIDTH", tmp_path)
    refused(["scenario", "import-geojson", str(tmp_path / "none.geojson"), "--out", str(tmp_path / "m.yaml")],
            capsys, "no such file", tmp_path)


def test_the_bundled_yaml_is_the_import_of_the_bundled_geojson(tmp_path, capsys):
    """Imported into the paper's arena, so that policies trained on 1000 x 600 m fly it."""
    out = tmp_path / "d.yaml"
    assert main(["scenario", "import-geojson", str(DISTRICT), "--out", str(out), "--arena", "1000,600"]) == 0
    capsys.readouterr()
    assert yaml.safe_load(out.read_text()) == yaml.safe_load((ROOT / "scenarios" / "district.yaml").read_text())


# -- pictures --------------------------------------------------------------------------------


def test_render_draws_polygons_with_their_holes(tmp_path):
    """The district's flight (reactive controller) as PNG and GIF: the cloister's courtyard is left
    open (its centre pixel is not grey) while its wall and the other buildings are grey."""
    from PIL import Image

    from hppo_uav import ManeuverEnv
    from hppo_uav.controllers.greedy import GreedyAvoidController
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import _figure, save_gif, save_png

    env = ManeuverEnv(str(ROOT / "scenarios" / "district.yaml"))
    flight = fly(env, GreedyAvoidController(env.config), seed=0)
    assert len(flight.polygons) == 9 and sum(len(h) for _, h in flight.polygons) == 1
    png = save_png(flight, tmp_path / "d.png")
    gif = save_gif(flight, tmp_path / "d.gif", max_frames=5)
    assert Image.open(png).size[0] > 100 and Image.open(gif).n_frames == 5
    _fig, canvas, scene = _figure(flight, dpi=100)
    canvas.draw()
    ax = scene.ax
    shell, holes = next(p for p in flight.polygons if p[1])
    grey = np.array([0x9a, 0x9a, 0x9a])

    def pixel(xy):
        px, py = ax.transData.transform(xy)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        return rgb[rgb.shape[0] - int(py), int(px)]

    hole_centre = np.mean(holes[0], axis=0)
    corner = np.asarray(shell[0])
    nearest = min(np.asarray(holes[0]), key=lambda v: float(np.hypot(*(v - corner))))
    wall = 0.5 * (corner + nearest)  # between a shell corner and the hole's corner next to it
    assert np.abs(pixel(hole_centre).astype(int) - grey).sum() > 60
    assert np.abs(pixel(wall).astype(int) - grey).sum() < 60
    assert "polygon threat" in [t.get_text() for t in ax.get_legend().get_texts()]


# -- the world with polygons -----------------------------------------------------------------


def _wall_map():
    """A 1 m thick wall across the way at x = 500, and a block with a courtyard further on."""
    from hppo_uav.world.scenario import FixedMap, PolygonThreat

    wall = PolygonThreat(((500.0, 100.0), (501.0, 100.0), (501.0, 500.0), (500.0, 500.0)))
    court = PolygonThreat(((700.0, 250.0), (800.0, 250.0), (800.0, 350.0), (700.0, 350.0)),
                          (((720.0, 330.0), (780.0, 330.0), (780.0, 270.0), (720.0, 270.0)),))
    return FixedMap(start_xy_m=(440.0, 300.0), target_xy_m=(950.0, 300.0), heading_deg=0.0, speed_mps=15.0,
                    polygon_threats=(wall, court), name="wall")


def test_the_world_collides_at_a_thin_wall_and_its_rays_see_it():
    from hppo_uav import ManeuverVectorEnv

    m = _wall_map()
    env = ManeuverVectorEnv(2, m, max_speed_mps=15.0)
    obs, _ = env.reset(seed=0)
    layout = env.config.observation_layout()
    rays = obs[0, layout["rays"]] * env.config.detection_range_m
    ahead = int(np.argmin(np.abs(env.config.ray_offsets_rad)))
    assert rays[ahead] == pytest.approx(60.0, abs=1e-4)  # float32 observation
    events = []
    for _ in range(10):
        _, _, term, _, info = env.step(np.array([[1.0, 0.0], [1.0, 0.0]]))
        events.append(int(info["event"][0]))
        if term[0]:
            break
    assert events[-1] == 2 and len(events) == 4  # collision on the 4th 15 m step (x 485 -> 500)
    assert env.pos[0, 0] == pytest.approx(500.0) and env.outputs.clearance[0] == pytest.approx(0.0)
    assert env.state.poly_engaged[0, 0]


def test_a_planned_flight_of_the_district_arrives_keeping_clear():
    """The planner's plan, flown by the env, arrives; its cells blocked by polygons lie within the
    margin of them (shapely buffer), and the flight keeps out of every polygon (shapely)."""
    from hppo_uav import ManeuverEnv
    from hppo_uav.controllers.planner import PlannerController, _blocked_cells, _no_polygons

    env = ManeuverEnv(str(ROOT / "scenarios" / "district.yaml"))
    obs, _ = env.reset(seed=0)
    ctl = PlannerController(env)
    done, info = False, {}
    while not done:
        obs, _, term, trunc, info = env.step(ctl(obs[None])[0])
        done = term or trunc
    assert info["event"] == "arrival" and ctl.plans[0].found
    flight = env.flight()
    zones = shapely.union_all([Polygon(s, h) for s, h in flight.polygons])
    assert shapely.LineString(flight.positions_m).distance(zones) > 0.0
    edges, first, bound = (a[0] for a in env.batch.state.polygons)
    no_pos, no_rad = np.zeros((0, 2)), np.zeros(0)
    blocked = _blocked_cells(no_pos, no_rad, edges, first, bound, 10.0, 10.0, 101, 61, 1000.0, 600.0)
    near = zones.buffer(10.0 + 1e-6)
    for a, b in zip(*np.nonzero(blocked), strict=True):
        if a < 100 and b < 60:
            assert near.contains(shapely.box(a * 10.0, b * 10.0, a * 10.0 + 10.0, b * 10.0 + 10.0))
    assert blocked[:100, :60].sum() > 50
    assert _no_polygons()[2].shape == (1, 3)
