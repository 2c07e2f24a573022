"""Pictures of a flight: PNG, GIF, rgb_array frames, and atomic writes."""

from __future__ import annotations

import ast
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

import hppo_uav
from hppo_uav.rollout import fly
from hppo_uav.viz import render
from hppo_uav.viz.render import draw_flight, frame_rgb, save_gif, save_png
from hppo_uav.world.flight import Flight


def straight(obs: np.ndarray) -> np.ndarray:
    """No acceleration, no turn: the UAV keeps its initial heading, which points at the target."""
    return np.zeros((len(obs), 2))


@pytest.fixture(scope="module")
def flight() -> Flight:
    env = hppo_uav.ManeuverEnv(scenario="paper-5", render_mode="rgb_array")
    f = fly(env, straight, seed=0)
    assert f.steps > 5 and f.threat_moving.any() and (~f.threat_moving).any()
    return f


def files_in(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def red_pixels(rgb: np.ndarray) -> int:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return int(((r > 180) & (g < 90) & (b < 90)).sum())


def grey_pixels(rgb: np.ndarray) -> int:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    flat = (abs(r - g) < 6) & (abs(g - b) < 6)
    return int((flat & (r > 130) & (r < 180)).sum())


def orange_pixels(rgb: np.ndarray) -> int:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return int(((r > 220) & (g > 110) & (g < 170) & (b < 80)).sum())


# -- PNG -----------------------------------------------------------------------------------------


def test_png_is_valid_and_parents_are_created(tmp_path: Path, flight: Flight) -> None:
    out = save_png(flight, tmp_path / "a" / "b" / "flight.png")
    assert out == tmp_path / "a" / "b" / "flight.png" and out.is_file()
    with Image.open(out) as im:
        assert im.format == "PNG"
        w, h = im.size
        im.verify()
    assert w == round(6.4 * 120)
    assert 0.3 * w < h < 1.2 * w
    assert files_in(tmp_path / "a" / "b") == {"flight.png"}


def test_png_dpi_scales_the_picture(tmp_path: Path, flight: Flight) -> None:
    with Image.open(save_png(flight, tmp_path / "lo.png", dpi=60)) as lo, \
            Image.open(save_png(flight, tmp_path / "hi.png", dpi=120)) as hi:
        assert abs(hi.size[0] - 2 * lo.size[0]) <= 1
        assert abs(hi.size[1] - 2 * lo.size[1]) <= 1


def test_png_shows_path_and_threats(tmp_path: Path, flight: Flight) -> None:
    with Image.open(save_png(flight, tmp_path / "f.png")) as im:
        rgb = np.asarray(im.convert("RGB"))
    assert red_pixels(rgb) > 100
    assert grey_pixels(rgb) > 1000
    assert orange_pixels(rgb) > 50


# -- GIF -----------------------------------------------------------------------------------------


def test_gif_has_at_most_max_frames(tmp_path: Path, flight: Flight) -> None:
    out = save_gif(flight, tmp_path / "g" / "flight.gif", fps=5, max_frames=8)
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert 1 < im.n_frames <= 8
        assert im.info.get("loop") == 0
        assert im.info.get("duration") == 200
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert last.shape[:2] == frame_rgb(flight).shape[:2]
    assert red_pixels(last) > 50
    assert files_in(tmp_path / "g") == {"flight.gif"}


def test_gif_takes_every_step_when_short(tmp_path: Path, flight: Flight) -> None:
    with Image.open(save_gif(flight, tmp_path / "all.gif", max_frames=1000)) as im:
        assert im.n_frames == flight.steps + 1


def test_gif_first_and_last_frames_differ(tmp_path: Path, flight: Flight) -> None:
    with Image.open(save_gif(flight, tmp_path / "f.gif", max_frames=5)) as im:
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert red_pixels(last) > red_pixels(first)
    assert (first[0, 0] == 255).all()  # the background stays pure white through the palette


@pytest.mark.parametrize(("steps", "max_frames"), [(0, 5), (1, 5), (21, 5), (21, 1), (500, 120), (119, 120)])
def test_frame_steps_are_even_and_end_at_the_last(steps: int, max_frames: int) -> None:
    chosen = render._frame_steps(steps, max_frames)
    assert chosen[-1] == steps
    assert 1 <= len(chosen) <= max_frames
    assert (np.diff(chosen) > 0).all()
    assert len(chosen) == min(max_frames, steps + 1)
    if len(chosen) > 2:
        gaps = np.diff(chosen)
        assert gaps.max() - gaps.min() <= 1


def test_bad_gif_arguments(tmp_path: Path, flight: Flight) -> None:
    with pytest.raises(ValueError, match="max_frames"):
        save_gif(flight, tmp_path / "x.gif", max_frames=0)
    with pytest.raises(ValueError, match="fps"):
        save_gif(flight, tmp_path / "x.gif", fps=0)
    assert files_in(tmp_path) == set()


# -- frames --------------------------------------------------------------------------------------


def test_env_render_has_a_fixed_shape() -> None:
    env = hppo_uav.ManeuverEnv(scenario="paper-5", render_mode="rgb_array")
    env.reset(seed=1)
    first = env.render()
    for _ in range(6):
        env.step(np.zeros(2))
    later = env.render()
    for frame in (first, later):
        assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
        assert frame.ndim == 3 and frame.shape[2] == 3
    assert first.shape == later.shape
    assert first.shape[1] == 640 and 200 < first.shape[0] < 640
    assert red_pixels(later) > red_pixels(first)


def test_env_without_render_mode_renders_nothing() -> None:
    env = hppo_uav.ManeuverEnv(scenario="paper-5")
    env.reset(seed=0)
    assert env.render() is None


def test_frame_is_not_blank(flight: Flight) -> None:
    rgb = frame_rgb(flight)
    colours = np.unique(rgb.reshape(-1, 3), axis=0)
    assert len(colours) > 20
    assert red_pixels(rgb) > 50
    assert grey_pixels(rgb) > 1000
    assert orange_pixels(rgb) > 30


def test_frame_shape_depends_only_on_the_arena(flight: Flight) -> None:
    shape = frame_rgb(flight).shape
    assert frame_rgb(flight, t=0).shape == shape
    assert frame_rgb(flight, t=3).shape == shape
    np.testing.assert_array_equal(frame_rgb(flight, t=-1), frame_rgb(flight))
    with pytest.raises(IndexError):
        frame_rgb(flight, t=flight.steps + 1)
    wide = frame_rgb(flight, width_px=333)
    assert wide.shape[1] == 333 and abs(wide.shape[0] - shape[0] * 333 / 640) <= 1


def test_frames_are_thread_safe(flight: Flight) -> None:
    steps = [0, 5, 10, flight.steps]
    serial = [frame_rgb(flight, t) for t in steps]
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(lambda t: frame_rgb(flight, t), steps))
    for a, b in zip(serial, parallel, strict=True):
        np.testing.assert_array_equal(a, b)


def test_draw_flight_on_own_axes(flight: Flight) -> None:
    fig = Figure(figsize=(6, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_flight(ax, flight, t=3)
    assert ax.get_title() == "paper-5 · in flight · 3 s"
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert ax.get_aspect() == 1.0
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"static threat", "moving threat", "UAV path", "start", "target"} <= set(labels)
    ax2 = fig.add_subplot()
    draw_flight(ax2, flight)
    assert ax2.get_title() == f"paper-5 · {flight.event.replace('_', ' ')} · {flight.steps:g} s"


# -- atomic writes -------------------------------------------------------------------------------


def test_parent_that_cannot_be_created_fails_cleanly(tmp_path: Path, flight: Flight) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    with pytest.raises(OSError):
        save_png(flight, blocker / "sub" / "f.png")
    with pytest.raises(OSError):
        save_gif(flight, blocker / "f.gif", max_frames=3)
    assert files_in(tmp_path) == {"blocker"}
    assert blocker.read_text() == "a file, not a folder"


def test_failed_png_keeps_the_existing_file(tmp_path: Path, flight: Flight,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    out = save_png(flight, tmp_path / "f.png")
    before = out.read_bytes()

    def broken(self, fh, *args, **kwargs):
        fh.write(b"\x89PNG half a picture")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(FigureCanvasAgg, "print_png", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        save_png(flight, out)
    assert out.read_bytes() == before
    assert files_in(tmp_path) == {"f.png"}


def test_failed_gif_keeps_the_existing_file(tmp_path: Path, flight: Flight,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    out = save_gif(flight, tmp_path / "f.gif", max_frames=3)
    before = out.read_bytes()

    def broken(self, fh, *args, **kwargs):
        fh.write(b"GIF89a half")
        raise OSError("disk full")

    monkeypatch.setattr(Image.Image, "save", broken)
    with pytest.raises(OSError, match="disk full"):
        save_gif(flight, out, max_frames=3)
    assert out.read_bytes() == before
    assert files_in(tmp_path) == {"f.gif"}


def test_overwrite_replaces_the_file(tmp_path: Path, flight: Flight) -> None:
    out = tmp_path / "f.png"
    out.write_bytes(b"old")
    save_png(flight, out)
    with Image.open(out) as im:
        assert im.format == "PNG"
    assert files_in(tmp_path) == {"f.png"}


# -- layering ------------------------------------------------------------------------------------


LEAF_MODULES = ("hppo_uav.files", "hppo_uav.errors", "hppo_uav.stats")


def test_viz_imports_nothing_above_the_world() -> None:
    for leaf in LEAF_MODULES:  # the leaves really import nothing of the project
        source = Path(render.__file__).parents[1] / (leaf.split(".")[1] + ".py")
        assert "hppo_uav" not in "".join(
            line for line in source.read_text().splitlines() if line.startswith(("import", "from"))), leaf
    tree = ast.parse(Path(render.__file__).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""]
        else:
            continue
        for name in names:
            if name.split(".")[0] == "hppo_uav":
                # the world, or a leaf utility that imports nothing of the project (the atomic writer)
                assert name.startswith("hppo_uav.world") or name in LEAF_MODULES, name
