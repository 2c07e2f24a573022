"""Cost of generating solvable layouts: microseconds per layout and per path check.

    python benchmarks/bench_layouts.py

For each preset: layouts drawn one at a time (one core) and in batches of 256 (all cores), through
``draw_layouts``, the function every reset uses; and the path check alone on candidate draws.
Each figure is the median of 3 runs.
"""

from __future__ import annotations

import statistics
import time

import numba as nb
import numpy as np

from hppo_uav.world.scenario import PRESETS, draw_layouts, pack_generator, path_exists


def _arrays(n: int, k: int):
    return (np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros((n, 2)), np.zeros((n, k, 2)),
            np.zeros((n, k, 2)), np.zeros((n, k)))


def layouts_us(spec, batch: int, total: int = 4096) -> tuple[float, float]:
    """Median wall microseconds per layout, and draws per accepted layout."""
    g = pack_generator(spec, 10.0)
    arrays = _arrays(batch, spec.n_threats)
    rngs = [np.random.default_rng(i) for i in range(batch)]
    idx = np.arange(batch)
    stats = np.zeros(3, dtype=np.int64)
    draw_layouts(rngs, idx, g, *arrays, stats, spec.name)  # compile
    runs = []
    for _ in range(3):
        stats[:] = 0
        t0 = time.perf_counter()
        for _ in range(max(1, total // batch)):
            draw_layouts(rngs, idx, g, *arrays, stats, spec.name)
        runs.append((time.perf_counter() - t0) / stats[0] * 1e6)
    return statistics.median(runs), (stats[0] + stats[1]) / stats[0]


@nb.njit(cache=True)
def _check_all(starts, centres, radii, arena_x, arena_y) -> int:
    n = 0
    for q in range(starts.shape[0]):
        n += path_exists(starts[q, 0], starts[q, 1], starts[q, 2], starts[q, 3], centres[q], radii[q],
                         arena_x, arena_y, 10.0, 10.0)
    return n


def path_check_us(spec, n: int = 4000) -> float:
    """Median microseconds per path check on candidate draws (clearances met, solvability unknown)."""
    rng = np.random.default_rng(0)
    (x0, x1), (y0, y1) = spec.start_box_m
    (u0, u1), (v0, v1) = spec.target_box_m
    k = spec.n_threats
    starts = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n),
                              rng.uniform(u0, u1, n), rng.uniform(v0, v1, n)])
    centres = np.zeros((n, k, 2))
    radii = np.zeros((n, k))
    for q in range(n):
        j = 0
        while j < k:
            r = rng.uniform(*spec.radius_range_m)
            c = rng.uniform((0, 0), (spec.arena.length_m, spec.arena.width_m))
            if (np.hypot(*(c - starts[q, :2])) - r >= spec.start_clearance_m
                    and np.hypot(*(c - starts[q, 2:])) - r >= spec.target_clearance_m):
                centres[q, j], radii[q, j] = c, r
                j += 1
    _check_all(starts[:2], centres[:2], radii[:2], spec.arena.length_m, spec.arena.width_m)
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        _check_all(starts, centres, radii, spec.arena.length_m, spec.arena.width_m)
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(runs)


def main() -> None:
    print("| preset | draws per layout | us per layout, one at a time | us per layout, batches of 256 "
          "| us per path check |")
    print("|---|---|---|---|---|")
    for name, spec in PRESETS.items():
        one, draws = layouts_us(spec, 1, total=2000)
        many, _ = layouts_us(spec, 256)
        print(f"| {name} | {draws:.2f} | {one:.1f} | {many:.1f} | {path_check_us(spec):.1f} |")


if __name__ == "__main__":
    main()
