"""Environment throughput: env-steps/s of the batched world against a naive one-env-at-a-time loop.

    python benchmarks/bench_env.py [--quick] [--json OUT.json]

Rows, each for batches of 1, 64, 256, 1024 and 4096 envs with 15 threats (8 static + 7 moving),
uniform random actions, through the public ``ManeuverVectorEnv.step`` (NEXT_STEP autoreset,
observation copies and info included):

- ``paper-15 generator``: every reset draws a fresh layout and runs the solvability check;
- ``paper-15 fixed map``: one frozen paper-15 layout, so a reset is a copy (the cost of the world
  itself, without layout generation).

The naive loop is the same code with numba switched off (NUMBA_DISABLE_JIT=1, in a subprocess):
64 single envs of the same scenario stepped one after another in Python. Each batched figure is
the median of 3 runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np

BATCHES = (1, 64, 256, 1024, 4096)
PRESET = "paper-15"


def _measure(make_env, n_envs: int, env_steps: int, repeats: int = 3) -> tuple[float, float]:
    """Median env-steps/s over repeats, and the mean episode length seen."""
    env = make_env(n_envs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(64, n_envs, 2))
    for k in range(5):
        env.step(actions[k])
    steps = max(50, env_steps // n_envs)
    rates, ended = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps):
            _, _, terminated, truncated, _ = env.step(actions[k % 64])
            ended += int((terminated | truncated).sum())
        rates.append(steps * n_envs / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates), repeats * steps * n_envs / max(ended, 1)


def _scenarios():
    import hppo_uav
    from hppo_uav.world.scenario import sample_map

    return {f"{PRESET} generator": PRESET, f"{PRESET} fixed map": sample_map(hppo_uav.PRESETS[PRESET], seed=0)}


def naive_rate(scenario, env_steps: int) -> float:
    """Steps/s of 64 batch-of-one envs stepped in a Python loop (run with numba disabled)."""
    import hppo_uav

    envs = [hppo_uav.ManeuverVectorEnv(1, scenario) for _ in range(64)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(64, 1, 2))
    t0 = time.perf_counter()
    done = 0
    while done < env_steps:
        for e in envs:
            e.step(actions[done % 64])
            done += 1
    return done / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--naive-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    budget = 200_000 if args.quick else 2_000_000
    naive_steps = 2_000 if args.quick else 10_000
    if args.naive_only:
        print(json.dumps({name: naive_rate(sc, naive_steps) for name, sc in _scenarios().items()}))
        return

    import hppo_uav

    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, __file__, "--naive-only"] + (["--quick"] if args.quick else []),
                         env=env, capture_output=True, text=True, check=True)
    naive = json.loads(out.stdout.strip().splitlines()[-1])

    results: dict[str, dict[int, float]] = {}
    episode_len: dict[str, float] = {}
    for name, scenario in _scenarios().items():
        results[name] = {}
        for n in BATCHES:
            rate, length = _measure(lambda k, sc=scenario: hppo_uav.make_vec_env(k, sc), n, budget)
            results[name][n] = rate
            episode_len[name] = length

    cpu = os.cpu_count()
    print(f"# env-steps/s, {PRESET} (8 static + 7 moving threats), random actions, median of 3; "
          f"{cpu} CPUs, {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print("each cell: env-steps/s (ratio to the naive loop of the same scenario: numba off, 64 single envs "
          "stepped one at a time, random actions)")
    header = "| scenario | mean episode (steps, batch 4096) | naive loop | " + " | ".join(f"batch {n}" for n in BATCHES)
    print(header + " |")
    print("|" + "---|" * (len(BATCHES) + 3))
    for name, per_batch in results.items():
        cells = " | ".join(f"{r / 1e6:.2f} M ({r / naive[name]:.0f}x)" for r in per_batch.values())
        print(f"| {name} | {episode_len[name]:.0f} | {naive[name]:,.0f} | {cells} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"naive": naive, "episode_len": episode_len, "cpus": cpu,
                       "rows": {k: {str(n): r for n, r in v.items()} for k, v in results.items()}}, f, indent=2)


if __name__ == "__main__":
    main()
