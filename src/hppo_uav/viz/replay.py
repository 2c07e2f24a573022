"""An interactive replay of recorded flights: one self-contained HTML page.

The page embeds the flights as JSON and a small hand-written script (``replay.js`` beside this
file, inlined into ``replay.html``); it loads nothing at view time and needs no server. It plays the
flights on a canvas (play, pause, step, a time slider, speed), draws the arena, the threats where
they are at the current step, start, target, each path so far, the focused flight's rays with their
readings and H-PPO's sub-goal, the planner's plan, and under the map plots of speed, turn rate, the
five weighted reward terms and the cumulative return with a cursor at the current step. Several
controllers' flights of one scenario are overlaid, each toggleable. ``window.replay`` exposes the
page's state (current step, drawn positions) for the browser test, ``tests/test_replay_browser.py``.

Numbers are rounded (positions to 1 cm, angles to 1e-4 rad, rays to 1e-3 of the range) so a
600-step page of three controllers stays well under 2 MB. Imports only ``world`` (and the colours
of ``viz.render``), like the pictures.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from hppo_uav.files import atomic_path
from hppo_uav.viz.render import (
    MOVING_COLOR,
    MOVING_EDGE,
    START_COLOR,
    STATIC_COLOR,
    STATIC_EDGE,
    TARGET_COLOR,
)
from hppo_uav.world.flight import Flight
from hppo_uav.world.physics import TERM_NAMES

__all__ = ["FLIGHT_COLORS", "ReplayFlight", "page_data", "page_html", "save_replay"]

FLIGHT_COLORS = ("#d62728", "#6a3d9a", "#1b9e77", "#8c564b", "#e7298a", "#386cb0", "#66a61e", "#444444")
"""Colour of each flight on the page, in the order given (the first is the paths' red of render.py)."""

TERM_LABELS = {"approach": "R_app (approach)", "safety": "R_safe (ray clearance)", "motion": "R_mot (motion to target)",
               "threats": "R_p (threats avoided / hit)", "outcome": "R_s (arrival / time)"}


@dataclass(frozen=True)
class ReplayFlight:
    """One controller's flight on the page."""

    label: str
    """Shown in the legend, e.g. "H-PPO (runs/h5)" or "planner"."""
    flight: Flight
    plan: dict[str, Any] | None = None
    """The planner's plan of this flight: ``found``, ``length_m``, ``compute_ms`` (None: not a planner).
    A found plan is flown exactly (``tests/test_planner.py``), so its path is the flight's path."""


def _r(values: np.ndarray | list, digits: int) -> list:
    """Rounded floats as a (nested) list, NaN as None (JSON has no NaN)."""
    a = np.round(np.asarray(values, dtype=np.float64), digits)
    out = a.tolist()
    if np.isnan(a).any():
        def clean(x):
            return [clean(v) for v in x] if isinstance(x, list) else (None if x != x else x)

        out = clean(out)
    return out


def _turn_rates(flight: Flight) -> np.ndarray:
    """(T,) heading change of each step over dt, wrapped to (-pi, pi], in degrees per second."""
    d = np.diff(np.asarray(flight.headings_rad, dtype=np.float64))
    d = (d + math.pi) % (2 * math.pi) - math.pi
    return np.degrees(d / flight.dt_s)


def _flight_data(entry: ReplayFlight, color: str) -> dict[str, Any]:
    f = entry.flight
    pos = np.asarray(f.positions_m, dtype=np.float64).reshape(-1, 2)
    rewards = np.asarray(f.rewards, dtype=np.float64).reshape(-1)
    data: dict[str, Any] = {
        "label": entry.label, "color": color, "event": f.event, "steps": f.steps,
        "length_m": round(f.path_length_m, 1), "time_s": round(f.flight_time_s, 3),
        "x": _r(pos[:, 0], 2), "y": _r(pos[:, 1], 2), "heading": _r(f.headings_rad, 4),
        "speed": _r(f.speeds_mps, 3), "turn_deg_s": _r(_turn_rates(f), 2),
        "reward": _r(rewards, 4), "return": _r(np.concatenate([[0.0], np.cumsum(rewards)]), 3),
        "terms": None, "rays": None, "subgoal": None, "plan": entry.plan,
    }
    if f.reward_terms is not None and f.reward_weights is not None:
        weighted = np.asarray(f.reward_terms, dtype=np.float64) * np.asarray(f.reward_weights)[None, :]
        data["terms"] = _r(weighted.T, 4)  # one row per term
        data["weights"] = _r(f.reward_weights, 4)
    if f.ray_fractions is not None and f.ray_offsets_rad is not None:
        data["rays"] = {"offsets_rad": _r(f.ray_offsets_rad, 4), "range_m": float(f.detection_range_m),
                        "fractions": _r(f.ray_fractions, 3)}
    if f.subgoal_xy_m is not None and f.subgoal_step is not None:
        g = np.asarray(f.subgoal_xy_m, dtype=np.float64).reshape(-1, 2)
        data["subgoal"] = {"x": _r(g[:, 0], 1), "y": _r(g[:, 1], 1),
                           "step": np.asarray(f.subgoal_step).astype(int).tolist(), "interval": f.subgoal_interval}
    return data


def _threats(flights: list[Flight]) -> dict[str, Any]:
    """The threats of the longest flight (they move the same whatever the UAV does), static ones
    once, moving ones at each step; the flights must agree on their common steps."""
    longest = max(flights, key=lambda f: f.steps)
    xy = np.asarray(longest.threat_xy_m, dtype=np.float64)
    for f in flights:
        other = np.asarray(f.threat_xy_m, dtype=np.float64)
        if other.shape[1:] != xy.shape[1:] or not np.allclose(other, xy[: len(other)], atol=1e-6):
            raise ValueError("the flights did not fly the same scenario (their threats differ)")
    moving = np.asarray(longest.threat_moving, dtype=bool).reshape(-1)
    radius = np.asarray(longest.threat_radius_m, dtype=np.float64).reshape(-1)
    return {
        "radius_m": _r(radius, 2), "moving": moving.tolist(),
        "start_xy": _r(xy[0], 2),
        # moving[k] -> track of (steps + 1) x 2, flattened per threat: [[x0, y0, x1, y1, ...], ...]
        "tracks": [_r(xy[:, k].reshape(-1), 2) for k in np.flatnonzero(moving)],
    }


def page_data(entries: list[ReplayFlight], title: str, subtitle: str = "") -> dict[str, Any]:
    """Everything the page draws, as plain JSON-able values."""
    if not entries:
        raise ValueError("a replay needs at least one flight")
    flights = [e.flight for e in entries]
    first = flights[0]
    target = np.asarray(first.target_xy_m, dtype=np.float64).reshape(2)
    for f in flights[1:]:
        same = (np.allclose(np.asarray(f.target_xy_m).reshape(2), target)
                and (f.arena_length_m, f.arena_width_m) == (first.arena_length_m, first.arena_width_m))
        if not same:
            raise ValueError("the flights did not fly the same scenario (arena or target differ)")
    return {
        "title": title, "subtitle": subtitle, "scenario": first.name, "dt_s": first.dt_s,
        "arena_m": [float(first.arena_length_m), float(first.arena_width_m)],
        "target_xy": _r(target, 2), "arrival_radius_m": float(first.arrival_radius_m),
        "start_xy": _r(np.asarray(first.positions_m)[0], 2),
        "max_steps": max(f.steps for f in flights),
        "term_names": list(TERM_NAMES), "term_labels": [TERM_LABELS[n] for n in TERM_NAMES],
        "colors": {"static": STATIC_COLOR, "static_edge": STATIC_EDGE, "moving": MOVING_COLOR,
                   "moving_edge": MOVING_EDGE, "start": START_COLOR, "target": TARGET_COLOR},
        "threats": _threats(flights),
        "flights": [_flight_data(e, FLIGHT_COLORS[j % len(FLIGHT_COLORS)]) for j, e in enumerate(entries)],
    }


def _asset(name: str) -> str:
    return resources.files("hppo_uav.viz").joinpath(name).read_text(encoding="utf-8")


def _html_text(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def page_html(entries: list[ReplayFlight], title: str, subtitle: str = "") -> str:
    """The whole page: the template with the script and the data inlined."""
    data = json.dumps(page_data(entries, title, subtitle), separators=(",", ":"), allow_nan=False)
    # Inside <script>, "</" could close the element: escape it (JSON allows "<\/").
    data = data.replace("</", "<\\/")
    parts = {"TITLE": _html_text(title), "DATA": data, "SCRIPT": _asset("replay.js")}
    return re.sub(r"\{\{(TITLE|DATA|SCRIPT)\}\}", lambda m: parts[m.group(1)], _asset("replay.html"))


def save_replay(entries: list[ReplayFlight], path: str | os.PathLike[str], title: str, subtitle: str = "") -> Path:
    """Write the page to path (parent folders created, written atomically)."""
    text = page_html(entries, title, subtitle)
    final = Path(path)
    with atomic_path(final) as tmp:
        tmp.write_bytes(text.encode("utf-8"))
    return final
