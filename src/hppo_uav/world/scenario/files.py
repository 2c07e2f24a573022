"""Scenario files: YAML read safely and validated field by field (a one-line error naming the first
bad field), and written whole or not at all. The format is documented in docs/scenarios.md."""

from __future__ import annotations

import dataclasses
import math
import reprlib
from pathlib import Path
from typing import Any

import yaml

from hppo_uav.errors import UserError
from hppo_uav.files import write_atomic
from hppo_uav.settings import bracket_depth
from hppo_uav.world.config import DisturbanceConfig, WorldConfig
from hppo_uav.world.polygons import pack_polygons, polygon_signed_distance
from hppo_uav.world.scenario.spec import (
    FAMILIES,
    MAX_ARENA_M,
    MAX_GAPS,
    MAX_GRID,
    MAX_NESTING,
    MAX_POLYGON_VERTICES,
    MAX_SCENARIO_BYTES,
    MAX_SPEED_MPS,
    MAX_THREATS,
    PRESETS,
    Arena,
    FixedMap,
    GeneratorSpec,
    PolygonThreat,
    Ring,
    Scenario,
    Threat,
    mixture,
)


def load_scenario(source: str | Path | Scenario) -> Scenario:
    """A preset name ("paper-5", "paper-10", "paper-15"), a YAML file path, or a scenario object."""
    if isinstance(source, (FixedMap, GeneratorSpec)):
        return source
    text = str(source)
    if text in PRESETS:
        return PRESETS[text]
    path = Path(text)
    if path.suffix.lower() not in (".yaml", ".yml") and not path.exists():
        raise UserError(f"unknown scenario {text!r}: not a preset ({', '.join(PRESETS)}) nor a YAML file")
    if not path.is_file():
        raise UserError(f"scenario file {text}: no such file")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise UserError(f"scenario file {text}: cannot be read ({exc.strerror})") from None
    if size > MAX_SCENARIO_BYTES:
        raise UserError(f"scenario file {text}: {size:,} bytes, more than the {MAX_SCENARIO_BYTES:,} a scenario "
                        f"may take (at most {MAX_THREATS} threats of each kind)")
    try:
        text_in = path.read_text()
        if bracket_depth(text_in) > MAX_NESTING:
            raise UserError(f"scenario file {text}: brackets nested more than {MAX_NESTING} deep: not a scenario")
        data = yaml.safe_load(text_in)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise UserError(f"scenario file {text}: not valid YAML{where}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"scenario file {text}: cannot be read ({exc.__class__.__name__})") from None
    except RecursionError:
        raise UserError(f"scenario file {text}: nested too deeply to be a scenario") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise UserError(f"scenario file {text}: not a readable scenario ({str(exc).splitlines()[0][:80]})") from None
    return scenario_from_dict(data, where=f"scenario file {text}", default_name=path.stem)


def scenario_from_dict(data: Any, where: str = "scenario", default_name: str = "scenario") -> Scenario:
    """Validate plain data (as read from YAML) into a scenario, naming the first bad field."""
    r = _Reader(where)
    r.mapping(data, "")
    if "disturbances" in data:  # the world's disturbances for this scenario (docs/robustness.md)
        data = dict(data)
        section = data.pop("disturbances")
        scenario = scenario_from_dict(data, where, default_name)
        disturbances = DisturbanceConfig.from_dict(section or {}, where=f"{where}: disturbances")
        return dataclasses.replace(scenario, disturbances=disturbances)
    kind = data.get("kind")
    if kind == "map":
        return _read_map(r, data, default_name)
    if kind == "generator":
        return _read_generator(r, data, default_name)
    if "kind" not in data:
        r.fail("kind", "is missing (must be 'map' or 'generator')")
    r.fail("kind", f"must be 'map' or 'generator', got {show(kind)}")
    raise AssertionError("unreachable")


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The YAML-ready form of a scenario; ``scenario_from_dict`` reads it back unchanged."""
    out = _layout_to_dict(scenario)
    if scenario.disturbances is not None:
        out["disturbances"] = dataclasses.asdict(scenario.disturbances)
    return out


def _layout_to_dict(scenario: Scenario) -> dict[str, Any]:
    arena = {"length_m": scenario.arena.length_m, "width_m": scenario.arena.width_m}
    if isinstance(scenario, FixedMap):
        out: dict[str, Any] = {
            "kind": "map",
            "name": scenario.name,
            "arena": arena,
            "start": {"x_m": scenario.start_xy_m[0], "y_m": scenario.start_xy_m[1],
                      "heading_deg": scenario.heading_deg},
            "target": {"x_m": scenario.target_xy_m[0], "y_m": scenario.target_xy_m[1]},
            "static_threats": [{"x_m": t.x_m, "y_m": t.y_m, "radius_m": t.radius_m}
                               for t in scenario.static_threats],
            "moving_threats": [{"x_m": t.x_m, "y_m": t.y_m, "radius_m": t.radius_m,
                                "vx_mps": t.vx_mps, "vy_mps": t.vy_mps} for t in scenario.moving_threats],
        }
        if scenario.speed_mps is not None:
            out["start"]["speed_mps"] = scenario.speed_mps
        if scenario.polygon_threats:
            out["polygon_threats"] = [
                {"shell": [list(v) for v in p.shell], **({"holes": [[list(v) for v in h] for h in p.holes]}
                                                        if p.holes else {})}
                for p in scenario.polygon_threats]
        return out
    s = scenario
    if s.mix:
        return {"kind": "generator", "name": s.name, "verified": s.verified, "mix": [
            {"scenario": m.name if PRESETS.get(m.name) == m else scenario_to_dict(m), "weight": w}
            for m, w in zip(s.mix, s.mix_weights, strict=True)]}
    polygons = {"polygons": s.n_polygons, "polygon_size_m": list(s.polygon_size_m)} if s.n_polygons else {}
    if s.family != "random":
        polygons = {"family": s.family, **{key: (list(v) if isinstance(v := getattr(s, key), tuple) else v)
                                           for key in FAMILY_FIELDS}}
    return {
        "kind": "generator",
        "name": s.name,
        "arena": arena,
        "start_box": {"x_m": list(s.start_box_m[0]), "y_m": list(s.start_box_m[1])},
        "target_box": {"x_m": list(s.target_box_m[0]), "y_m": list(s.target_box_m[1])},
        "static_threats": s.n_static,
        "moving_threats": s.n_moving,
        "radius_m": list(s.radius_range_m),
        "threat_speed_mps": s.threat_speed_mps,
        "start_clearance_m": s.start_clearance_m,
        "target_clearance_m": s.target_clearance_m,
        "heading_jitter_deg": s.heading_jitter_deg,
        "path_margin_m": s.path_margin_m,
        "grid_cell_m": s.grid_cell_m,
        "max_threat_redraws": s.max_threat_redraws,
        "max_draws": s.max_draws,
        "verified": s.verified,
        **polygons,
    }


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write the scenario as YAML; the file appears whole or not at all (temp file, then rename)."""
    write_atomic(path, yaml.safe_dump(scenario_to_dict(scenario), sort_keys=False))


class _Reader:
    """Field-by-field validation with messages like "scenario file x.yaml: start.x_m: ..."."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, path: str, why: str) -> None:
        raise UserError(f"{self.where}: {path}: {why}" if path else f"{self.where}: {why}")

    def mapping(self, value: Any, path: str, allowed: set[str] | None = None) -> dict:
        if not isinstance(value, dict):
            self.fail(path, f"must be a mapping, got {type(value).__name__}")
        if len(value) > 64:
            self.fail(path, f"has {len(value)} fields, more than any part of a scenario has")
        if allowed is not None:
            for key in value:
                if key not in allowed:
                    name = str(key) if isinstance(key, str) and key.isprintable() and len(key) < 60 else show(key)
                    self.fail(_join(path, name), "is not a known field")
        return value

    def number(self, parent: dict, key: str, path: str, default: Any = ..., lo: float | None = None,
               hi: float | None = None, positive: bool = False) -> float:
        full = _join(path, key)
        if key not in parent:
            if default is ...:
                self.fail(full, "is missing")
            return default
        v = _as_number(parent[key])
        if v is None or not math.isfinite(v):
            self.fail(full, f"must be a finite number, got {show(parent[key])}")
        if positive and v <= 0:
            self.fail(full, f"must be > 0, got {v!r}")
        if lo is not None and v < lo:
            self.fail(full, f"must be >= {lo:g}, got {v!r}")
        if hi is not None and v > hi:
            self.fail(full, f"must be <= {hi:g}, got {v!r}")
        return float(v)

    def integer(self, parent: dict, key: str, path: str, default: int, lo: int = 0, hi: int = 10**9) -> int:
        full = _join(path, key)
        v = parent.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            self.fail(full, f"must be an integer in [{lo}, {hi}], got {show(v)}")
        return int(v)

    def interval(self, parent: dict, key: str, path: str, default: tuple[float, float],
                 lo: float, hi: float) -> tuple[float, float]:
        full = _join(path, key)
        if key not in parent:
            return default
        v = parent[key]
        pair = [_as_number(e) for e in v] if isinstance(v, (list, tuple)) and len(v) == 2 else None
        if pair is None or any(e is None or not math.isfinite(e) for e in pair):
            self.fail(full, f"must be a pair of numbers [low, high], got {show(v)}")
        a, b = pair
        if a > b:
            self.fail(full, f"low must not exceed high, got {v!r}")
        if a < lo or b > hi:
            self.fail(full, f"must lie within [{lo:g}, {hi:g}], got {v!r}")
        return (a, b)


def show(value: Any) -> str:
    """A value for an error message, cut short (a YAML alias can make a small file a huge tree)."""
    return reprlib.repr(value)


def _as_number(v: Any) -> float | None:
    """A YAML number as float; also a string that reads as one (YAML 1.1 loads 1e3 as a string)."""
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return None
    return None


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _read_arena(r: _Reader, data: dict) -> Arena:
    a = r.mapping(data.get("arena", {}), "arena", {"length_m", "width_m"})
    return Arena(r.number(a, "length_m", "arena", 1000.0, positive=True, hi=MAX_ARENA_M),
                 r.number(a, "width_m", "arena", 600.0, positive=True, hi=MAX_ARENA_M))


def _read_map(r: _Reader, data: dict, default_name: str) -> FixedMap:
    r.mapping(data, "", {"kind", "name", "arena", "start", "target", "static_threats", "moving_threats",
                         "polygon_threats"})
    arena = _read_arena(r, data)
    ax, ay = arena.length_m, arena.width_m
    if "start" not in data:
        r.fail("start", "is missing")
    s = r.mapping(data["start"], "start", {"x_m", "y_m", "heading_deg", "speed_mps"})
    start = (r.number(s, "x_m", "start", lo=0, hi=ax), r.number(s, "y_m", "start", lo=0, hi=ay))
    heading = r.number(s, "heading_deg", "start", 0.0)
    speed = r.number(s, "speed_mps", "start", None, positive=True, hi=MAX_SPEED_MPS)
    if "target" not in data:
        r.fail("target", "is missing")
    t = r.mapping(data["target"], "target", {"x_m", "y_m"})
    target = (r.number(t, "x_m", "target", lo=0, hi=ax), r.number(t, "y_m", "target", lo=0, hi=ay))
    apart, arrival = math.hypot(target[0] - start[0], target[1] - start[1]), WorldConfig.arrival_radius_m
    if apart <= arrival:
        r.fail("target", f"lies {apart:g} m from the start, within the arrival radius ({arrival:g} m): "
                         "the flight would be over before it began")

    def threats(key: str, moving: bool) -> tuple[Threat, ...]:
        items = data.get(key, []) or []
        if not isinstance(items, list):
            r.fail(key, f"must be a list, got {type(items).__name__}")
        if len(items) > MAX_THREATS:
            r.fail(key, f"has {len(items)} threats, more than {MAX_THREATS}")
        allowed = {"x_m", "y_m", "radius_m"} | ({"vx_mps", "vy_mps"} if moving else set())
        out = []
        for j, item in enumerate(items):
            p = f"{key}[{j}]"
            d = r.mapping(item, p, allowed)
            th = Threat(r.number(d, "x_m", p, lo=0, hi=ax), r.number(d, "y_m", p, lo=0, hi=ay),
                        r.number(d, "radius_m", p, positive=True, hi=MAX_ARENA_M),
                        r.number(d, "vx_mps", p, 0.0, lo=-MAX_SPEED_MPS, hi=MAX_SPEED_MPS) if moving else 0.0,
                        r.number(d, "vy_mps", p, 0.0, lo=-MAX_SPEED_MPS, hi=MAX_SPEED_MPS) if moving else 0.0)
            for label, (px, py) in (("start", start), ("target", target)):
                if math.hypot(px - th.x_m, py - th.y_m) < th.radius_m:
                    r.fail(p, f"covers the {label} point")
            out.append(th)
        return tuple(out)

    name = data.get("name", default_name)
    if not isinstance(name, str):
        r.fail("name", f"must be a string, got {show(name)}")
    polygons = _read_polygons(r, data, arena, start, target)
    return FixedMap(start, target, heading, speed, threats("static_threats", False),
                    threats("moving_threats", True), arena, name, polygon_threats=polygons)


def _read_polygons(r: _Reader, data: dict, arena: Arena, start, target) -> tuple[PolygonThreat, ...]:
    """The ``polygon_threats:`` list: each ``{shell: [[x, y], ...], holes: [[[x, y], ...], ...]}``,
    validated by ``validate_polygon`` and kept inside the arena and off the start and the target."""
    items = data.get("polygon_threats", []) or []
    if not isinstance(items, list):
        r.fail("polygon_threats", f"must be a list, got {type(items).__name__}")
    if len(items) > MAX_THREATS:
        r.fail("polygon_threats", f"has {len(items)} polygons, more than {MAX_THREATS}")
    out: list[PolygonThreat] = []
    total = 0
    for j, item in enumerate(items):
        p = f"polygon_threats[{j}]"
        d = r.mapping(item, p, {"shell", "holes"})
        if "shell" not in d:
            r.fail(_join(p, "shell"), "is missing")
        holes = d.get("holes", []) or []
        if not isinstance(holes, list):
            r.fail(_join(p, "holes"), f"must be a list of rings, got {type(holes).__name__}")
        rings = [_read_ring(r, d["shell"], _join(p, "shell"))]
        rings += [_read_ring(r, h, f"{p}.holes[{m}]") for m, h in enumerate(holes)]
        total += sum(len(ring) for ring in rings)
        if total > MAX_POLYGON_VERTICES:
            r.fail("polygon_threats", f"has more than {MAX_POLYGON_VERTICES} vertices in all")
        poly = validate_polygon(rings[0], rings[1:], lambda why, p=p: r.fail(p, why))
        for x, y in poly.shell:  # a zone may cross the border, but not reach absurdly far
            if not (-MAX_ARENA_M <= x <= 2 * MAX_ARENA_M and -MAX_ARENA_M <= y <= 2 * MAX_ARENA_M):
                r.fail(_join(p, "shell"), f"vertex ({x:g}, {y:g}) lies farther than {MAX_ARENA_M:g} m "
                                          "outside the arena")
        for label, point in (("start", start), ("target", target)):
            if polygon_distance(poly, point) <= 0.0:
                r.fail(p, f"covers the {label} point")
        out.append(poly)
    return tuple(out)


def _read_ring(r: _Reader, value: Any, path: str) -> list[tuple[float, float]]:
    """A ring of [x, y] pairs in metres (closed or not: a last vertex equal to the first is dropped)."""
    if not isinstance(value, list):
        r.fail(path, f"must be a list of [x, y] vertices, got {type(value).__name__}")
    ring = []
    for m, v in enumerate(value):
        pair = [_as_number(e) for e in v] if isinstance(v, (list, tuple)) and len(v) == 2 else None
        if pair is None or any(e is None or not math.isfinite(e) for e in pair):
            r.fail(f"{path}[{m}]", f"must be a vertex [x, y] of two finite numbers, got {show(v)}")
        ring.append((float(pair[0]), float(pair[1])))
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring.pop()
    if len(ring) < 3:
        r.fail(path, f"has {len(ring)} distinct vertices; a ring needs at least 3")
    return ring


def validate_polygon(shell, holes, fail) -> PolygonThreat:
    """A valid polygon from a shell ring and hole rings (open or closed), or ``fail(why)`` with a
    one-line reason: shapely (GEOS) decides validity (no self-intersection, holes inside their shell
    and apart, no zero area); the orientation is normalised (shell counter-clockwise, holes
    clockwise), so the rings' given direction never matters."""
    import shapely
    from shapely.geometry import Polygon
    from shapely.geometry.polygon import orient

    poly = Polygon(shell, holes)
    if not poly.is_valid:
        fail(f"is not a valid polygon ({shapely.is_valid_reason(poly)})")
    if poly.area <= 0.0:
        fail("has zero area")
    poly = orient(poly, 1.0)

    def ring(r) -> Ring:
        return tuple((float(x), float(y)) for x, y in r.coords[:-1])

    return PolygonThreat(ring(poly.exterior), tuple(ring(h) for h in poly.interiors))


def polygon_distance(poly: PolygonThreat, point) -> float:
    """Signed distance from a point to the polygon (negative inside), by the physics' own function."""
    edges, first, _ = pack_polygons([(poly.shell, poly.holes)])
    return float(polygon_signed_distance(float(point[0]), float(point[1]), edges, 0, int(first[1])))


FAMILY_FIELDS = ("wall_count", "wall_x_m", "wall_radius_m", "wall_tilt_deg", "gap_count", "gap_width_m",
                 "far_gap_share", "corridor_width_m", "corridor_length_m")
"""The structured families' settings, by their names in a file and in GeneratorSpec."""


def _read_family(r: _Reader, data: dict, spec: GeneratorSpec) -> GeneratorSpec:
    """The ``family:`` of a generator file and its settings (docs/curriculum.md)."""
    family = data.get("family", "random")
    if family not in FAMILIES:
        r.fail("family", f"must be one of {', '.join(FAMILIES)}, got {show(family)}")
    given = [key for key in FAMILY_FIELDS if key in data]
    if family == "random" and given:
        r.fail(given[0], "belongs to a structured family: set family to walls, corridor or crossing")
    if family != "random" and spec.n_polygons:
        r.fail("family", "a structured family draws circles: it cannot go with polygons")
    if family == "random":
        return spec
    ax = spec.arena.length_m

    def counts(key: str, hi: int) -> tuple[int, int]:
        lo_hi = r.interval(data, key, "", getattr(spec, key), 0, hi)
        if any(v != int(v) for v in lo_hi):
            r.fail(key, f"must be a pair of whole numbers, got {show(data[key])}")
        return (int(lo_hi[0]), int(lo_hi[1]))

    def lengths(key: str, lo: float = 1.0) -> tuple[float, float]:
        return r.interval(data, key, "", getattr(spec, key), lo, MAX_ARENA_M)

    out = dataclasses.replace(
        spec, family=family, wall_count=counts("wall_count", 16), wall_x_m=r.interval(data, "wall_x_m", "",
                                                                                       spec.wall_x_m, 0, ax),
        wall_radius_m=lengths("wall_radius_m"), wall_tilt_deg=r.number(data, "wall_tilt_deg", "", spec.wall_tilt_deg,
                                                                       lo=0, hi=60),
        gap_count=counts("gap_count", MAX_GAPS), gap_width_m=lengths("gap_width_m"),
        far_gap_share=r.number(data, "far_gap_share", "", spec.far_gap_share, lo=0, hi=1),
        corridor_width_m=lengths("corridor_width_m"), corridor_length_m=lengths("corridor_length_m"))
    if out.wall_count[0] < 1:
        r.fail("wall_count", f"must be at least 1, got {list(out.wall_count)}")
    if out.n_threats > MAX_THREATS:
        r.fail("wall_radius_m", f"walls of circles this small take {out.n_threats} threats, more than {MAX_THREATS}")
    return out


def _read_mixture(r: _Reader, data: dict, default_name: str, where: str) -> GeneratorSpec:
    """``mix: [{scenario: PRESET or a generator mapping, weight: W}, ...]``: each layout from one member."""
    r.mapping(data, "", {"kind", "name", "mix", "verified"})
    name = data.get("name", default_name)
    if not isinstance(name, str):
        r.fail("name", f"must be a string, got {show(name)}")
    verified = data.get("verified", False)
    if not isinstance(verified, bool):
        r.fail("verified", f"must be true or false, got {show(verified)}")
    items = data["mix"]
    if not isinstance(items, list) or not items:
        r.fail("mix", f"must be a non-empty list of {{scenario: ..., weight: ...}}, got {show(items)}")
    if len(items) > 64:
        r.fail("mix", f"has {len(items)} members, more than 64")
    members, weights = [], []
    for j, item in enumerate(items):
        p = f"mix[{j}]"
        d = r.mapping(item, p, {"scenario", "weight"})
        if "scenario" not in d:
            r.fail(_join(p, "scenario"), "is missing")
        source = d["scenario"]
        if isinstance(source, str) and source in PRESETS:
            member = PRESETS[source]
        elif isinstance(source, dict):
            member = scenario_from_dict(source, where=f"{where}: {p}.scenario", default_name=f"{name}-{j}")
        else:
            r.fail(_join(p, "scenario"), f"must be a preset name ({', '.join(PRESETS)}) or a generator mapping, "
                                         f"got {show(source)}")
        if not isinstance(member, GeneratorSpec):
            r.fail(_join(p, "scenario"), "is a fixed map; a mixture's members are generators")
        members.append(member)
        weights.append(r.number(d, "weight", p, 1.0, lo=0))
    try:
        return mixture(name, members, weights, verified=verified)
    except UserError as exc:
        r.fail("mix", str(exc).split(": ", 1)[-1])
        raise


def _read_generator(r: _Reader, data: dict, default_name: str) -> GeneratorSpec:
    if "mix" in data:
        return _read_mixture(r, data, default_name, r.where)
    known = {"kind", "name", "arena", "start_box", "target_box", "static_threats", "moving_threats",
             "radius_m", "threat_speed_mps", "start_clearance_m", "target_clearance_m",
             "heading_jitter_deg", "path_margin_m", "grid_cell_m", "max_threat_redraws", "max_draws", "verified",
             "polygons", "polygon_size_m", "family", *FAMILY_FIELDS}
    r.mapping(data, "", known)
    base = GeneratorSpec()
    arena = _read_arena(r, data)
    ax, ay = arena.length_m, arena.width_m

    def box(key: str, default: tuple) -> tuple:
        if key not in data:
            return default
        b = r.mapping(data[key], key, {"x_m", "y_m"})
        return (r.interval(b, "x_m", key, default[0], 0, ax), r.interval(b, "y_m", key, default[1], 0, ay))

    name = data.get("name", default_name)
    if not isinstance(name, str):
        r.fail("name", f"must be a string, got {show(name)}")
    verified = data.get("verified", base.verified)
    if not isinstance(verified, bool):
        r.fail("verified", f"must be true or false, got {show(verified)}")
    radius = r.interval(data, "radius_m", "", base.radius_range_m, 0, MAX_ARENA_M)
    if radius[0] <= 0:
        r.fail("radius_m", f"must be > 0, got {list(radius)!r}")
    spec = GeneratorSpec(
        n_static=r.integer(data, "static_threats", "", 0 if data.get("polygons") else base.n_static, hi=MAX_THREATS),
        n_moving=r.integer(data, "moving_threats", "", 0 if data.get("polygons") else base.n_moving, hi=MAX_THREATS),
        radius_range_m=radius,
        threat_speed_mps=r.number(data, "threat_speed_mps", "", base.threat_speed_mps, lo=0, hi=MAX_SPEED_MPS),
        start_box_m=box("start_box", base.start_box_m),
        target_box_m=box("target_box", base.target_box_m),
        start_clearance_m=r.number(data, "start_clearance_m", "", base.start_clearance_m, lo=0),
        target_clearance_m=r.number(data, "target_clearance_m", "", base.target_clearance_m, lo=0),
        heading_jitter_deg=r.number(data, "heading_jitter_deg", "", base.heading_jitter_deg, lo=0, hi=180),
        path_margin_m=r.number(data, "path_margin_m", "", base.path_margin_m, lo=0),
        grid_cell_m=r.number(data, "grid_cell_m", "", base.grid_cell_m, positive=True,
                             lo=max(arena.length_m, arena.width_m) / MAX_GRID),
        max_threat_redraws=r.integer(data, "max_threat_redraws", "", base.max_threat_redraws, lo=1, hi=100_000),
        max_draws=r.integer(data, "max_draws", "", base.max_draws, lo=1, hi=1_000_000),
        verified=verified,
        arena=arena,
        name=name,
        n_polygons=r.integer(data, "polygons", "", base.n_polygons, hi=MAX_THREATS),
        polygon_size_m=r.interval(data, "polygon_size_m", "", base.polygon_size_m, 1.0, MAX_ARENA_M),
    )
    if spec.n_polygons and spec.n_threats:
        r.fail("polygons", "a generator draws circles or polygons, not both: set static_threats and "
                           "moving_threats to 0 with polygons")
    return _read_family(r, data, spec)
