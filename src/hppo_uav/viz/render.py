"""Pictures of a recorded flight, in the style of the paper's Fig. 13 (map) and Fig. 14 (animation).

Static threats are grey discs (polygon threats grey polygons, holes left open), moving threats
orange discs with a dashed outline where they started and a thin line of their track, the UAV path
is red, the start a green triangle and the target a blue star inside a dashed circle of the arrival
radius. Everything is drawn with the Agg backend on
a private ``Figure`` (never pyplot), so it needs no display and is safe to call from threads.
Files are written atomically: a failed write leaves any earlier file untouched and no partial file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, PathPatch, Polygon, Rectangle
from matplotlib.path import Path as MplPath
from matplotlib.transforms import ScaledTranslation
from PIL import Image

from hppo_uav.files import atomic_path
from hppo_uav.world.flight import Flight

__all__ = ["draw_flight", "frame_rgb", "save_gif", "save_png"]

STATIC_COLOR = "#9a9a9a"
STATIC_EDGE = "#5f5f5f"
MOVING_COLOR = "#f28e2b"
MOVING_EDGE = "#b35806"
PATH_COLOR = "#d62728"
START_COLOR = "#2ca02c"
TARGET_COLOR = "#1f5fbf"

_FIG_WIDTH_IN = 6.4
_LEFT_IN, _RIGHT_IN, _TOP_IN, _BOTTOM_IN = 0.62, 0.2, 0.34, 0.82
_MAX_AXES_W_IN = _FIG_WIDTH_IN - _LEFT_IN - _RIGHT_IN
_MAX_AXES_H_IN = 5.6
_PAD_FRAC = 0.02
_EVENT_WORDS = {"none": "in flight", "out_of_bounds": "out of bounds"}


# -- drawing -------------------------------------------------------------------------------------


def _pad(flight: Flight) -> float:
    return _PAD_FRAC * max(flight.arena_length_m, flight.arena_width_m)


def _last(flight: Flight, t: int | None) -> int:
    """Step t as a row index, counting from the end when negative (None: the last step)."""
    steps = flight.steps
    if t is None:
        return steps
    row = int(t) + (steps + 1 if t < 0 else 0)
    if not 0 <= row <= steps:
        raise IndexError(f"step {t} is outside this flight's steps 0..{steps}")
    return row


def _title(flight: Flight, t: int) -> str:
    event = flight.event if t == flight.steps else "none"
    seconds = round(t * flight.dt_s, 2)
    parts = [flight.name] if flight.name else []
    parts += [_EVENT_WORDS.get(event, event.replace("_", " ")), f"{seconds:.10g} s"]
    return " · ".join(parts)


def _polygon_patch(shell, holes) -> PathPatch:
    """A polygon threat with its holes as one patch (a compound path: holes are left empty)."""
    vertices, codes = [], []
    for ring in (shell, *holes):
        ring = np.asarray(ring, dtype=float).reshape(-1, 2)
        vertices += [*ring, ring[0]]
        codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(ring) - 1) + [MplPath.CLOSEPOLY]
    return PathPatch(MplPath(vertices, codes), facecolor=STATIC_COLOR, edgecolor=STATIC_EDGE, linewidth=0.8,
                     alpha=0.9, zorder=2)


class _Scene:
    """The artists of one flight on one Axes; ``update(t)`` moves the time-dependent ones to step t."""

    def __init__(self, ax: Axes, flight: Flight) -> None:
        self.ax = ax
        self.flight = flight
        length, width = float(flight.arena_length_m), float(flight.arena_width_m)
        pad = _pad(flight)
        ax.set_xlim(-pad, length + pad)
        ax.set_ylim(-pad, width + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.tick_params(labelsize=8)
        arena = Rectangle((0.0, 0.0), length, width, fill=False, edgecolor="black", linewidth=1.2, zorder=9)
        ax.add_patch(arena)

        radii = np.asarray(flight.threat_radius_m, dtype=float).reshape(-1)
        xy = np.asarray(flight.threat_xy_m, dtype=float).reshape(len(flight.positions_m), len(radii), 2)
        moving = np.asarray(flight.threat_moving, dtype=bool).reshape(-1)
        self.threat_xy = xy
        self.moving_idx = np.flatnonzero(moving)
        # Threats are clipped to the arena: the part of a disc outside it plays no role.
        for k in np.flatnonzero(~moving):
            ax.add_patch(Circle(tuple(xy[0, k]), radii[k], facecolor=STATIC_COLOR, edgecolor=STATIC_EDGE,
                                linewidth=0.8, alpha=0.9, zorder=2)).set_clip_path(arena)
        for shell, holes in flight.polygons:
            ax.add_patch(_polygon_patch(shell, holes)).set_clip_path(arena)
        self.moving_discs: list[Circle] = []
        self.tracks: list[Line2D] = []
        for k in self.moving_idx:
            ax.add_patch(Circle(tuple(xy[0, k]), radii[k], fill=False, edgecolor=MOVING_EDGE, linewidth=0.8,
                                linestyle=(0, (3, 3)), alpha=0.6, zorder=2)).set_clip_path(arena)
            (track,) = ax.plot([], [], color=MOVING_COLOR, linewidth=0.9, alpha=0.9, zorder=3)
            self.tracks.append(track)
            disc = Circle(tuple(xy[0, k]), radii[k], facecolor=MOVING_COLOR, edgecolor=MOVING_EDGE,
                          linewidth=0.8, alpha=0.85, zorder=4)
            ax.add_patch(disc).set_clip_path(arena)
            self.moving_discs.append(disc)

        target = np.asarray(flight.target_xy_m, dtype=float).reshape(2)
        ax.add_patch(Circle(tuple(target), float(flight.arrival_radius_m), fill=False, edgecolor=TARGET_COLOR,
                            linewidth=1.0, linestyle=(0, (4, 3)), zorder=5))
        ax.plot(*target, marker="*", markersize=13, color=TARGET_COLOR, markeredgecolor="white",
                markeredgewidth=0.6, linestyle="none", zorder=6)
        pos = np.asarray(flight.positions_m, dtype=float).reshape(-1, 2)
        self.pos = pos
        self.heading = np.asarray(flight.headings_rad, dtype=float).reshape(-1)
        ax.plot(*pos[0], marker="^", markersize=9, color=START_COLOR, markeredgecolor="black",
                markeredgewidth=0.6, linestyle="none", zorder=6)
        (self.path,) = ax.plot([], [], color=PATH_COLOR, linewidth=1.8, solid_capstyle="round", zorder=7)
        # A small arrowhead centred on the UAV, pointing along its heading.
        size = 0.024 * max(length, width)
        self._arrow_shape = size * np.array([[0.7, 0.0], [-0.7, 0.5], [-0.4, 0.0], [-0.7, -0.5]])
        self.uav = Polygon(self._arrow_shape, closed=True, facecolor=PATH_COLOR, edgecolor="black",
                           linewidth=0.6, zorder=8)
        ax.add_patch(self.uav)
        self.title = ax.set_title("", fontsize=10)
        self._legend(bool((~moving).any()), bool(moving.any()), bool(flight.polygons))

    def _legend(self, has_static: bool, has_moving: bool, has_polygons: bool = False) -> None:
        handles: list[Line2D] = []

        def entry(label: str, **kw: object) -> None:
            handles.append(Line2D([], [], linestyle="none", label=label, **kw))  # type: ignore[arg-type]

        if has_static:
            entry("static threat", marker="o", markersize=9, markerfacecolor=STATIC_COLOR,
                  markeredgecolor=STATIC_EDGE)
        if has_polygons:
            entry("polygon threat", marker="s", markersize=9, markerfacecolor=STATIC_COLOR,
                  markeredgecolor=STATIC_EDGE)
        if has_moving:
            entry("moving threat", marker="o", markersize=9, markerfacecolor=MOVING_COLOR,
                  markeredgecolor=MOVING_EDGE)
        handles.append(Line2D([], [], color=PATH_COLOR, linewidth=1.8, label="UAV path"))
        entry("start", marker="^", markersize=8, color=START_COLOR, markeredgecolor="black",
              markeredgewidth=0.6)
        entry("target", marker="*", markersize=11, color=TARGET_COLOR, markeredgecolor="white",
              markeredgewidth=0.6)
        ax = self.ax
        # Anchored a fixed distance below the axes (past the x label), so it never covers the arena.
        below = ax.transAxes + ScaledTranslation(0.0, -0.42, ax.figure.dpi_scale_trans)
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=below,
                  ncol=len(handles), fontsize=8, frameon=False, handlelength=1.6, handletextpad=0.4,
                  columnspacing=1.2, borderaxespad=0.0)

    @property
    def dynamic(self) -> list:
        """The artists that ``update`` changes, in drawing order."""
        return [*self.tracks, *self.moving_discs, self.path, self.uav, self.title]

    def update(self, t: int) -> None:
        for track, disc, k in zip(self.tracks, self.moving_discs, self.moving_idx, strict=True):
            track.set_data(self.threat_xy[: t + 1, k, 0], self.threat_xy[: t + 1, k, 1])
            disc.set_center(tuple(self.threat_xy[t, k]))
        self.path.set_data(self.pos[: t + 1, 0], self.pos[: t + 1, 1])
        b = self.heading[t]
        rot = np.array([[np.cos(b), -np.sin(b)], [np.sin(b), np.cos(b)]])
        self.uav.set_xy(self._arrow_shape @ rot.T + self.pos[t])
        self.title.set_text(_title(self.flight, t))


def draw_flight(ax: Axes, flight: Flight, t: int | None = None) -> None:
    """Draw the arena, threats, target and the UAV path up to step t (None: the last step) on ax.

    The legend sits below the axes; leave about 0.8 in under the axes for the x label and legend.
    """
    scene = _Scene(ax, flight)
    scene.update(_last(flight, t))


# -- figures -------------------------------------------------------------------------------------


def _layout(flight: Flight) -> tuple[float, list[float]]:
    """Figure height (in) for the fixed figure width, and the axes rectangle in figure fractions.

    Depends only on the arena size, so every frame of every flight in one arena has the same size.
    """
    pad = _pad(flight)
    aspect = (flight.arena_width_m + 2 * pad) / (flight.arena_length_m + 2 * pad)
    axes_w = _MAX_AXES_W_IN
    axes_h = axes_w * aspect
    if axes_h > _MAX_AXES_H_IN:
        axes_h = _MAX_AXES_H_IN
        axes_w = axes_h / aspect
    height = _BOTTOM_IN + axes_h + _TOP_IN
    left = _LEFT_IN + (_MAX_AXES_W_IN - axes_w) / 2
    rect = [left / _FIG_WIDTH_IN, _BOTTOM_IN / height, axes_w / _FIG_WIDTH_IN, axes_h / height]
    return height, rect


def _figure(flight: Flight, dpi: float, width_px: int | None = None) -> tuple[Figure, FigureCanvasAgg, _Scene]:
    height_in, rect = _layout(flight)
    if width_px is not None:
        # Exact pixel size: dpi from the width, a quarter pixel extra so Agg's rounding down is exact.
        dpi = width_px / _FIG_WIDTH_IN
        height_px = round(height_in * dpi)
        size = ((width_px + 0.25) / dpi, (height_px + 0.25) / dpi)
    else:
        size = (_FIG_WIDTH_IN, height_in)
    fig = Figure(figsize=size, dpi=dpi, facecolor="white")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes(rect)
    return fig, canvas, _Scene(ax, flight)


def _frame_size(flight: Flight, width_px: int) -> tuple[int, int]:
    height_in, _ = _layout(flight)
    return round(height_in * width_px / _FIG_WIDTH_IN), width_px


def _rgb(canvas: FigureCanvasAgg, shape: tuple[int, int]) -> np.ndarray:
    buf = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(buf[: shape[0], : shape[1], :3])


def frame_rgb(flight: Flight, t: int | None = None, width_px: int = 640) -> np.ndarray:
    """The picture at step t (None: the last) as an (H, W, 3) uint8 array; H and W depend only on the arena."""
    if width_px < 64:
        raise ValueError(f"width_px must be at least 64, got {width_px}")
    shape = _frame_size(flight, width_px)
    _, canvas, scene = _figure(flight, 100.0, width_px)
    scene.update(_last(flight, t))
    canvas.draw()
    return _rgb(canvas, shape)


# -- files ---------------------------------------------------------------------------------------


def save_png(flight: Flight, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Draw the whole flight to a PNG at path (parent folders created, written atomically)."""
    _, canvas, scene = _figure(flight, dpi)
    scene.update(flight.steps)
    final = Path(path)
    with atomic_path(final) as tmp, open(tmp, "wb") as fh:
        canvas.print_png(fh)
    return final


def _frame_steps(steps: int, max_frames: int) -> np.ndarray:
    """At most max_frames steps spread evenly over 0..steps, always including the last."""
    if max_frames < 1:
        raise ValueError(f"max_frames must be at least 1, got {max_frames}")
    if max_frames == 1:
        return np.array([steps])
    n = min(max_frames, steps + 1)
    return np.unique(np.round(np.linspace(0, steps, n)).astype(int))


def _blit_frames(canvas: FigureCanvasAgg, scene: _Scene, steps: np.ndarray,
                 shape: tuple[int, int]) -> Iterator[np.ndarray]:
    """Draw the static picture once, then per step restore it and draw only the moving artists."""
    for a in scene.dynamic:
        a.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(canvas.figure.bbox)
    renderer = canvas.get_renderer()
    for t in steps:
        scene.update(int(t))
        canvas.restore_region(background)
        for a in scene.dynamic:
            a.draw(renderer)
        yield _rgb(canvas, shape)


def save_gif(flight: Flight, path: str | os.PathLike[str], fps: float = 10, max_frames: int = 120,
             width_px: int = 640) -> Path:
    """An animation of the flight (threats moving, path growing) as a looping GIF at path.

    Steps are subsampled evenly to at most max_frames frames, the last step always included.
    """
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    steps = _frame_steps(flight.steps, max_frames)
    shape = _frame_size(flight, width_px)
    _, canvas, scene = _figure(flight, 100.0, width_px)
    frames = list(_blit_frames(canvas, scene, steps, shape))
    # One palette for all frames (from the last, which has the whole path), so colours do not flicker.
    to_palette = _PaletteMap(frames[-1])
    images = [to_palette.image(rgb) for rgb in frames]
    final = Path(path)
    with atomic_path(final) as tmp, open(tmp, "wb") as fh:
        images[0].save(fh, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(20, round(1000 / fps)), loop=0, optimize=False, disposal=1)
    return final


def _packed(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 colours as one int per pixel, 0xRRGGBB."""
    c = rgb.astype(np.int32)
    return (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]


class _PaletteMap:
    """Maps RGB frames exactly onto one 256-colour palette made from a reference frame.

    The palette holds the reference's most frequent colours exactly (white, the flat fills, text)
    plus a median-cut spread of the rest for anti-aliased edges. Every other colour goes to its
    nearest palette entry, looked up once and cached (Pillow's own mapping is only 5-6-5 bit exact).
    """

    def __init__(self, reference: np.ndarray, frequent: int = 128) -> None:
        colours, counts = np.unique(_packed(reference).ravel(), return_counts=True)
        top = colours[np.argsort(counts)[::-1][:frequent]]
        spread = Image.fromarray(reference).quantize(colors=256 - len(top), method=Image.Quantize.MEDIANCUT,
                                                     dither=Image.Dither.NONE)
        used = np.unique(np.asarray(spread))
        extra = np.asarray(spread.getpalette() or [0, 0, 0], dtype=np.uint8).reshape(-1, 3)[used]
        merged = np.unique(np.concatenate([top, _packed(extra)]))[:256]
        self.palette = np.stack([(merged >> 16) & 255, (merged >> 8) & 255, merged & 255], axis=1)
        self._known = np.zeros(0, dtype=np.int32)  # colours seen so far (sorted) and their entries
        self._entry = np.zeros(0, dtype=np.uint8)

    def indices(self, rgb: np.ndarray) -> np.ndarray:
        """The palette index of every pixel of an (H, W, 3) uint8 frame."""
        colours, inverse = np.unique(_packed(rgb).ravel(), return_inverse=True)
        at = np.searchsorted(self._known, colours)
        hit = at < len(self._known)
        hit[hit] = self._known[at[hit]] == colours[hit]
        new = colours[~hit]
        if new.size:
            cols = np.stack([(new >> 16) & 255, (new >> 8) & 255, new & 255], axis=1)
            d = ((cols[:, None, :] - self.palette[None, :, :]) ** 2).sum(axis=2)
            known = np.concatenate([self._known, new])
            entry = np.concatenate([self._entry, d.argmin(axis=1).astype(np.uint8)])
            order = np.argsort(known)
            self._known, self._entry = known[order], entry[order]
        entries = self._entry[np.searchsorted(self._known, colours)]
        return entries[inverse].reshape(rgb.shape[:2])

    def image(self, rgb: np.ndarray) -> Image.Image:
        im = Image.fromarray(self.indices(rgb))  # "L", made "P" by putpalette
        flat = np.zeros((256, 3), dtype=np.uint8)
        flat[: len(self.palette)] = self.palette
        im.putpalette(flat.ravel().tolist())
        return im
