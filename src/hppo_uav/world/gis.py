"""Scenes from GIS data: a GeoJSON file of no-fly zones and the start and target, as a fixed map.

GeoJSON (RFC 7946) Polygon and MultiPolygon features become polygon threats (holes kept); Point
features whose property ``"role"`` is ``"start"`` or ``"target"`` become those (a start may carry
``"heading_deg"``, counter-clockwise from east). Longitude and latitude are projected to local metres by
pyproj on an azimuthal equidistant projection centred on the features (distances from the centre
exact, a few millimetres of distortion across a district); never by a hand-written formula. The
arena is the features' bounding box grown by a margin, or a given size with the features centred in
it (zones then cut at the border). Every check names the feature and field; nothing is written
unless the whole file is valid.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from hppo_uav.errors import UserError
from hppo_uav.world.scenario import MAX_ARENA_M, FixedMap, scenario_from_dict, show

MAX_GEOJSON_BYTES = 4 * 1024 * 1024
"""Largest GeoJSON file read (a district of a few thousand vertices takes well under this)."""
ZONE_TYPES = ("Polygon", "MultiPolygon")


def import_geojson(path: str | Path, margin_m: float = 50.0, arena_m: tuple[float, float] | None = None,
                   name: str | None = None) -> FixedMap:
    """The fixed map of a GeoJSON file (see the module docstring); a ``UserError`` naming the
    feature and field for anything malformed."""
    import pyproj
    import shapely
    from shapely.geometry import Polygon, box

    where = f"GeoJSON file {path}"
    zones, points = _read_features(Path(path), where)
    lons = [lon for ring_set in zones for ring in ring_set[1] for lon, _ in ring] + [p[1][0] for p in points]
    lats = [lat for ring_set in zones for ring in ring_set[1] for _, lat in ring] + [p[1][1] for p in points]
    lon0 = 0.5 * (min(lons) + max(lons))
    lat0 = 0.5 * (min(lats) + max(lats))
    crs = pyproj.CRS.from_proj4(f"+proj=aeqd +lat_0={lat0!r} +lon_0={lon0!r} +datum=WGS84 +units=m +no_defs")
    to_m = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)

    def project(ring):
        xs, ys = to_m.transform([c[0] for c in ring], [c[1] for c in ring])
        return list(zip(xs, ys, strict=True))

    def mm(v: float) -> float:  # millimetres: finer than the 7 decimals of degrees (about 1 cm) a file holds
        return round(v, 3)

    projected = [(label, [project(r) for r in rings]) for label, rings in zones]
    placed = {role: to_m.transform(lon, lat) for role, (lon, lat), _ in points}
    xs = [x for _, rings in projected for x, _ in rings[0]] + [p[0] for p in placed.values()]
    ys = [y for _, rings in projected for _, y in rings[0]] + [p[1] for p in placed.values()]
    if arena_m is None:
        x_lo, y_lo = min(xs) - margin_m, min(ys) - margin_m
        length, width = max(xs) + margin_m - x_lo, max(ys) + margin_m - y_lo
    else:
        length, width = arena_m
        x_lo = 0.5 * (min(xs) + max(xs)) - 0.5 * length
        y_lo = 0.5 * (min(ys) + max(ys)) - 0.5 * width
    if length > MAX_ARENA_M or width > MAX_ARENA_M:
        raise UserError(f"{where}: the features span {length:,.0f} x {width:,.0f} m, more than the "
                        f"{MAX_ARENA_M:,.0f} m an arena side may have")
    arena_box = box(0.0, 0.0, length, width)
    polygons: list[dict[str, Any]] = []
    for label, rings in projected:
        shifted = [[(mm(x - x_lo), mm(y - y_lo)) for x, y in ring] for ring in rings]
        poly = Polygon(shifted[0], shifted[1:])
        if not poly.is_valid:
            raise UserError(f"{where}: {label}: is not a valid polygon ({shapely.is_valid_reason(poly)})")
        if arena_m is not None:  # a given arena: cut the zones at its border
            parts = poly.intersection(arena_box)
            pieces = [g for g in getattr(parts, "geoms", [parts]) if isinstance(g, Polygon) and g.area > 0]
        else:
            pieces = [poly]
        for piece in pieces:
            polygons.append({"shell": [list(c) for c in piece.exterior.coords[:-1]],
                             "holes": [[list(c) for c in h.coords[:-1]] for h in piece.interiors]})
    start = placed["start"]
    target = placed["target"]
    heading = next(h for role, _, h in points if role == "start")
    if heading is None:
        heading = math.degrees(math.atan2(target[1] - start[1], target[0] - start[0]))
    for role, (x, y) in (("start", start), ("target", target)):
        if not (0.0 <= x - x_lo <= length and 0.0 <= y - y_lo <= width):
            raise UserError(f"{where}: the {role} point lies outside the given arena {length:g} x {width:g} m")
    data = {"kind": "map", "name": name or Path(path).stem,
            "arena": {"length_m": mm(length), "width_m": mm(width)},
            "start": {"x_m": mm(start[0] - x_lo), "y_m": mm(start[1] - y_lo), "heading_deg": round(heading, 3)},
            "target": {"x_m": mm(target[0] - x_lo), "y_m": mm(target[1] - y_lo)},
            "polygon_threats": polygons}
    scenario = scenario_from_dict(data, where=where, default_name=data["name"])
    assert isinstance(scenario, FixedMap)
    return scenario


def _read_features(path: Path, where: str):
    """(zones, points) of the file: zones as (label, rings of (lon, lat)), points as (role, (lon, lat),
    heading_deg or None); exactly one start and one target."""
    if not path.is_file():
        raise UserError(f"{where}: no such file")
    if path.stat().st_size > MAX_GEOJSON_BYTES:
        raise UserError(f"{where}: {path.stat().st_size:,} bytes, more than the {MAX_GEOJSON_BYTES:,} read")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, OSError) as exc:
        raise UserError(f"{where}: cannot be read ({exc.__class__.__name__})") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{where}: not valid JSON at line {exc.lineno}") from None
    except RecursionError:
        raise UserError(f"{where}: nested too deeply to be GeoJSON") from None
    if isinstance(data, dict) and data.get("type") == "Feature":
        features, prefix = [data], "feature"
    elif isinstance(data, dict) and data.get("type") == "FeatureCollection":
        features, prefix = data.get("features"), "features"
        if not isinstance(features, list):
            raise UserError(f"{where}: features: must be a list, got {show(features)}")
    else:
        kind = data.get("type") if isinstance(data, dict) else type(data).__name__
        raise UserError(f"{where}: type: must be 'FeatureCollection' or 'Feature', got {show(kind)}")
    zones, points = [], []
    for j, feature in enumerate(features):
        label = prefix if prefix == "feature" else f"features[{j}]"
        if not isinstance(feature, dict) or feature.get("type") != "Feature":
            raise UserError(f"{where}: {label}: must be a Feature object")
        geometry = feature.get("geometry")
        props = feature.get("properties") or {}
        if not isinstance(geometry, dict):
            raise UserError(f"{where}: {label}.geometry: must be a geometry object, got {show(geometry)}")
        if not isinstance(props, dict):
            raise UserError(f"{where}: {label}.properties: must be an object, got {show(props)}")
        kind = geometry.get("type")
        coords = geometry.get("coordinates")
        if kind == "Point":
            role = props.get("role")
            if role not in ("start", "target"):
                raise UserError(f"{where}: {label}.properties.role: a Point must have role 'start' or "
                                f"'target', got {show(role)}")
            heading = props.get("heading_deg")
            if heading is not None and (isinstance(heading, bool) or not isinstance(heading, (int, float))
                                        or not math.isfinite(heading)):
                raise UserError(f"{where}: {label}.properties.heading_deg: must be a finite number, "
                                f"got {show(heading)}")
            points.append((role, _position(coords, f"{label}.geometry.coordinates", where), heading))
        elif kind == "Polygon":
            zones.append((label, _rings(coords, f"{label}.geometry.coordinates", where)))
        elif kind == "MultiPolygon":
            if not isinstance(coords, list) or not coords:
                raise UserError(f"{where}: {label}.geometry.coordinates: must be a non-empty list of polygons")
            for m, part in enumerate(coords):
                zones.append((f"{label} (part {m})", _rings(part, f"{label}.geometry.coordinates[{m}]", where)))
        else:
            raise UserError(f"{where}: {label}.geometry.type: must be Polygon, MultiPolygon or Point, got {show(kind)}")
    for role in ("start", "target"):
        n = sum(p[0] == role for p in points)
        if n != 1:
            raise UserError(f"{where}: needs exactly one Point with role '{role}', found {n}")
    return zones, points


def _position(value: Any, label: str, where: str) -> tuple[float, float]:
    """A GeoJSON position [lon, lat] (an altitude, if any, ignored), in range."""
    if (not isinstance(value, list) or len(value) not in (2, 3)
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in value)):
        raise UserError(f"{where}: {label}: must be a position [longitude, latitude], got {show(value)}")
    lon, lat = float(value[0]), float(value[1])
    if not -180.0 <= lon <= 180.0:
        raise UserError(f"{where}: {label}: longitude {lon:g} lies outside [-180, 180]")
    if not -90.0 <= lat <= 90.0:
        raise UserError(f"{where}: {label}: latitude {lat:g} lies outside [-90, 90]")
    return lon, lat


def _rings(value: Any, label: str, where: str) -> list[list[tuple[float, float]]]:
    """A Polygon's coordinates: linear rings, each closed (last position = first) of >= 4 positions."""
    if not isinstance(value, list) or not value:
        raise UserError(f"{where}: {label}: must be a non-empty list of linear rings")
    rings = []
    for m, ring in enumerate(value):
        ring_label = f"{label}[{m}]"
        if not isinstance(ring, list) or len(ring) < 4:
            raise UserError(f"{where}: {ring_label}: a linear ring needs at least 4 positions")
        positions = [_position(p, f"{ring_label}[{q}]", where) for q, p in enumerate(ring)]
        if positions[0] != positions[-1]:
            raise UserError(f"{where}: {ring_label}: the ring is open (its last position must equal its first)")
        rings.append(positions[:-1])
    return rings
