"""Throughput of the world with polygon threats: env-steps/s on a fixed map of 20 polygons of 8 vertices.

    python benchmarks/bench_polygons.py [--quick] [--json OUT.json]

Rows, each for batches of 64, 256, 1024 and 4096 envs, uniform random actions, through the public
``ManeuverVectorEnv.step`` (NEXT_STEP autoreset, observation copies and info included), as
``bench_env.py`` measures the circle world:

- ``20 polygons x 8 vertices``: a fixed map of 20 concave octagons (stars of alternating radii,
  30-45 m across) on a 5 x 4 grid of the paper's 1000 x 600 m arena, 160 edges;
- ``paper-15 fixed map``: one frozen paper-15 layout (15 circles), measured in the same run, so the
  ratio between the rows is free of the machine's load of the moment.

Each figure is the median of 3 runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform

BATCHES = (64, 256, 1024, 4096)


def polygon_map():
    """The benchmark's fixed map: 20 concave octagons of 8 vertices each."""
    from hppo_uav.world.scenario import FixedMap, PolygonThreat

    polys = []
    for a in range(5):
        for b in range(4):
            cx, cy = 160.0 + 170.0 * a, 90.0 + 140.0 * b
            rot = 0.3 * (a + 2 * b)
            ring = tuple((cx + (45.0 if j % 2 == 0 else 30.0) * math.cos(rot + j * math.pi / 4),
                          cy + (45.0 if j % 2 == 0 else 30.0) * math.sin(rot + j * math.pi / 4)) for j in range(8))
            polys.append(PolygonThreat(ring))
    return FixedMap(start_xy_m=(30.0, 300.0), target_xy_m=(980.0, 300.0), polygon_threats=tuple(polys),
                    name="20 polygons x 8 vertices")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    budget = 200_000 if args.quick else 2_000_000

    import hppo_uav
    from bench_env import _measure  # the same measurement as the circle world's (this folder)
    from hppo_uav.world.scenario import sample_map

    scenarios = {"20 polygons x 8 vertices": polygon_map(),
                 "paper-15 fixed map": sample_map(hppo_uav.PRESETS["paper-15"], seed=0)}
    results: dict[str, dict[int, float]] = {name: {} for name in scenarios}
    episode_len: dict[str, float] = {}
    for n in BATCHES:  # the rows alternate per batch, so both see the same load
        for name, scenario in scenarios.items():
            rate, length = _measure(lambda k, sc=scenario: hppo_uav.make_vec_env(k, sc), n, budget)
            results[name][n] = rate
            episode_len[name] = length
    print(f"# env-steps/s, random actions, median of 3; {os.cpu_count()} CPUs, "
          f"{platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print("| scenario | mean episode (steps, batch 4096) | " + " | ".join(f"batch {n}" for n in BATCHES) + " |")
    print("|" + "---|" * (len(BATCHES) + 2))
    for name, per_batch in results.items():
        cells = " | ".join(f"{r / 1e6:.2f} M" for r in per_batch.values())
        print(f"| {name} | {episode_len[name]:.0f} | {cells} |")
    ratio = {n: results["20 polygons x 8 vertices"][n] / results["paper-15 fixed map"][n] for n in BATCHES}
    print("polygons / circles: " + ", ".join(f"batch {n} {r:.2f}" for n, r in ratio.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": {k: {str(n): r for n, r in v.items()} for k, v in results.items()},
                       "episode_len": episode_len, "cpus": os.cpu_count()}, f, indent=2)


if __name__ == "__main__":
    main()
