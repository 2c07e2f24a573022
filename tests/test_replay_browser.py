"""The replay page in a real browser: headless Chromium (Debian's package, installed by
scripts/test.sh) opens a page made by ``hppo-uav replay``, plays it to the end, and the page's own
state and pixels are checked against the recorded flights.

Without Chromium the test skips on a developer's machine and fails in CI (``CI=true``), so a CI
that lost its browser cannot pass silently.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from chromium_cdp import Chromium, find_chromium
from hppo_uav.replays import replay


@pytest.fixture(scope="module")
def browser():
    exe = find_chromium()
    if exe is None:
        message = "no Chromium on PATH (scripts/test.sh installs Debian's chromium)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    with Chromium(exe) as b:
        yield b


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """H-PPO (shipped paper-5) with the planner and the reactive controller on test seed 0."""
    out = tmp_path_factory.mktemp("replay") / "flight.html"
    path, entries = replay("shipped", "paper-5", 0, "planner,reactive", out)
    return path, [e.flight for e in entries]


def _expected(flight, step: int) -> np.ndarray:
    return flight.positions_m[min(step, flight.steps)]


def _pixel(b: Chromium, i: int) -> list[int]:
    """The map canvas's colour under the i-th flight's drawn UAV."""
    return b.js(f"""(() => {{
        const d = replay.drawn[{i}], c = document.getElementById('map'), r = window.devicePixelRatio || 1;
        return Array.from(c.getContext('2d').getImageData(Math.round(d.px * r), Math.round(d.py * r), 1, 1).data);
    }})()""")


def _rgb(hex_color: str) -> list[int]:
    return [int(hex_color[k:k + 2], 16) for k in (1, 3, 5)]


def test_the_page_plays_to_the_end_and_draws_the_recorded_flights(browser, page):
    path, flights = page
    b = browser
    b.open(path)
    assert b.js("window.replay && window.replay.ready") is True
    n_steps = max(f.steps for f in flights)
    assert b.js("replay.data.max_steps") == n_steps
    labels = b.js("replay.data.flights.map(f => f.label)")
    assert labels[0].startswith("H-PPO") and labels[1].startswith("planner") and labels[2].startswith("reactive")

    # Play to the end at a fast speed, then compare every drawn frame with the recording.
    b.js("replay.setSpeed(300); replay.play()")
    assert b.js("""new Promise(done => { const t0 = performance.now();
        (function wait() { if (replay.ended || performance.now() - t0 > 20000) done(replay.ended);
                           else setTimeout(wait, 25); })(); })""", await_promise=True) is True
    assert b.js("replay.step") == n_steps and b.js("replay.playing") is False
    history = b.js("replay.history")
    assert len(history) >= 5 and history[-1]["step"] == n_steps
    assert [h["step"] for h in history] == sorted(h["step"] for h in history)
    for frame in history:
        for flight, xy in zip(flights, frame["xy"], strict=True):
            np.testing.assert_allclose(xy, _expected(flight, frame["step"]), atol=0.006)
    # Each flight ended as recorded, and the page says so.
    drawn = b.js("replay.drawn")
    assert all(d["ended"] for d in drawn)
    text = b.js("document.getElementById('legend').innerText")
    for f in flights:
        assert f.event.replace("_", " ") in text

    # The slider: an input event moves the page to that step.
    for step in (0, 7, 37, n_steps // 2 + 3):
        b.js(f"(() => {{ const s = document.getElementById('slider'); s.value = '{step}';"
             "s.dispatchEvent(new Event('input')); })()")
        assert b.js("replay.step") == step
        for flight, d in zip(flights, b.js("replay.drawn"), strict=True):
            np.testing.assert_allclose([d["x_m"], d["y_m"]], _expected(flight, step), atol=0.006)
            assert d["px"] == pytest.approx(b.js(f"replay.mapPixel({d['x_m']}, {d['y_m']})[0]"))

    # The toggles: each flight alone is drawn in its colour at its position; hidden, it is not.
    step = 37
    b.js(f"replay.setStep({step})")
    colors = b.js("replay.data.flights.map(f => f.color)")
    for i in range(len(flights)):
        for j in range(len(flights)):
            want = i == j
            box = f"document.getElementById('show-flight-{j}')"
            if b.js(f"{box}.checked") != want:
                b.js(f"{box}.click()")
        assert b.js("replay.state.visible") == [j == i for j in range(len(flights))]
        assert _pixel(b, i)[:3] == _rgb(colors[i]), f"flight {i} is drawn in its colour at its recorded position"
        b.js(f"document.getElementById('show-flight-{i}').click()")  # hide it too
        assert b.js(f"replay.state.visible[{i}]") is False
        assert _pixel(b, i)[:3] != _rgb(colors[i])
        b.js(f"document.getElementById('show-flight-{i}').click()")
    for j in range(len(flights)):
        if not b.js(f"document.getElementById('show-flight-{j}').checked"):
            b.js(f"document.getElementById('show-flight-{j}').click()")
    # Focus moves the readout (rays, reward terms) to another flight.
    b.js("document.getElementById('focus-flight-2').click()")
    assert b.js("replay.state.focus") == 2
    assert labels[2] in b.js("document.getElementById('readout-title').textContent")
    b.js("document.getElementById('focus-flight-0').click()")

    # A screenshot is a picture, not a blank page.
    b.js(f"replay.setStep({n_steps // 2})")
    shot = np.asarray(Image.open(io.BytesIO(b.screenshot_png())).convert("RGB"), dtype=np.float64)
    assert shot.shape[0] > 600 and shot.shape[1] > 1000
    assert shot.std() > 20, "the screenshot has contrast"
    assert len(np.unique(shot.reshape(-1, 3), axis=0)) > 200, "many colours: threats, paths, plots, text"

    assert b.console_errors() == []


def test_without_chromium_the_browser_test_fails_in_ci(tmp_path):
    """CI=true and no browser on PATH: the test above fails instead of skipping."""
    env = {**os.environ, "CI": "true", "PATH": str(Path(sys.executable).parent)}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "plays_to_the_end",
                          str(Path(__file__))], env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 1, run.stdout[-2000:]
    assert "no Chromium on PATH" in run.stdout and "1 error" in run.stdout
