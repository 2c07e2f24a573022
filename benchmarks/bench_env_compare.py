"""World throughput of two source trees side by side: a change's cost, measured in one run.

    python benchmarks/bench_env_compare.py OLD_SRC NEW_SRC [--rounds 7] [--cells fixed/still/1,...]

e.g. ``git worktree add /tmp/base main`` (or ``git archive main src | tar -x -C /tmp/base``), then
``python benchmarks/bench_env_compare.py /tmp/base/src src``. Two worker processes, one per tree,
stay alive with their envs built and warmed up; each round measures every cell in both, alternating
which goes first, so both see the same machine. A cell is scenario/disturbances/batch: "fixed" (one
frozen paper-15 layout: the world alone) or "generator" (fresh layouts), "still" or "all" (every
disturbance of bench_disturbances.py on), and the batch size; each measurement steps
``ManeuverVectorEnv.step`` (NEXT_STEP autoreset, random actions) for about 100,000 env steps. The
table gives each tree's median rate and the median over rounds of the paired ratio new / old.
Set NUMBA_NUM_THREADS=1 to compare the per-env work without the threads' scheduling noise.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

CELLS = ("fixed/still/1,fixed/still/64,fixed/still/1024,fixed/still/4096,generator/still/1,generator/still/1024,"
         "fixed/all/1,fixed/all/256,fixed/all/1024")
ALL_ON = {"wind_mps": 3.0, "gust_std_mps": 1.0, "ray_noise_frac": 0.1, "ray_dropout_prob": 0.1,
          "ray_quantum_m": 1.0, "position_noise_m": 2.0, "heading_noise_deg": 2.0, "action_delay_steps": 2,
          "threat_speed_jitter_frac": 0.2, "threat_heading_jitter_deg": 20.0}


def worker(cells: list[str]) -> None:
    """Build and warm every cell's env, then measure the cell named on each line of stdin."""
    import numpy as np

    import hppo_uav
    from hppo_uav.world.scenario import sample_map

    fixed = sample_map(hppo_uav.PRESETS["paper-15"], seed=0)
    envs = {}
    for cell in cells:
        scenario, disturbances, n = cell.split("/")
        kw = {"disturbances": ALL_ON} if disturbances == "all" else {}
        env = hppo_uav.ManeuverVectorEnv(int(n), fixed if scenario == "fixed" else "paper-15", **kw)
        env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (64, int(n), 2))
        for k in range(5):
            env.step(actions[k])
        envs[cell] = (env, actions)
    print("ready", flush=True)
    for line in sys.stdin:
        env, actions = envs[line.strip()]
        steps = max(50, 100_000 // env.num_envs)
        t0 = time.perf_counter()
        for k in range(steps):
            env.step(actions[k % 64])
        print(steps * env.num_envs / (time.perf_counter() - t0), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", nargs="?", help="the first tree's src folder")
    ap.add_argument("new", nargs="?", help="the second tree's src folder")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--cells", default=CELLS)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    cells = args.cells.split(",")
    if args.worker:
        worker(cells)
        return
    if not args.old or not args.new:
        ap.error("give the two src folders")
    procs = {}
    for tag, src in (("old", args.old), ("new", args.new)):
        procs[tag] = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", "--cells", args.cells],
                                      env=dict(os.environ, PYTHONPATH=os.path.abspath(src)), stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True, cwd="/")
    for p in procs.values():
        if p.stdout.readline().strip() != "ready":
            raise SystemExit("a worker failed to start")
    rates: dict[str, dict[str, list[float]]] = {c: {"old": [], "new": []} for c in cells}
    for r in range(args.rounds):
        for cell in cells:
            for tag in ("old", "new") if r % 2 == 0 else ("new", "old"):
                procs[tag].stdin.write(cell + "\n")
                procs[tag].stdin.flush()
                rates[cell][tag].append(float(procs[tag].stdout.readline()))
    for p in procs.values():
        p.stdin.close()
        p.wait()
    print(json.dumps({"old": args.old, "new": args.new, "rounds": args.rounds,
                      "threads": os.environ.get("NUMBA_NUM_THREADS", "default")}))
    print(f"| cell | old M steps/s | new M steps/s | new / old (median of {args.rounds} paired rounds) |")
    print("|---|---|---|---|")
    for cell in cells:
        old, new = rates[cell]["old"], rates[cell]["new"]
        ratio = statistics.median(y / x for x, y in zip(old, new, strict=True))
        print(f"| {cell} | {statistics.median(old) / 1e6:.3f} | {statistics.median(new) / 1e6:.3f} | {ratio:.3f} |")


if __name__ == "__main__":
    main()
