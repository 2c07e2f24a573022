"""Training throughput of runs sharing the machine as the grid runs them: the world's numba threads
left at numba's default (one per core) against limited to the run's torch threads.

    python benchmarks/bench_workers.py [--runs 2] [--algos sac ppo] [--steps-sac 24000] [--steps-ppo 131072]

For each setting, ``--runs`` training processes start together (one torch thread each, as
``hppo-uav reproduce`` and ``python -m hppo_uav.experiments.targets`` run them) on paper-15, and each
reports its env-steps/s after a warm-up row. Quote the ratio of the medians: the machine is shared and
noisy. The two settings run one after the other in this one invocation.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

CHILD = r"""
import json, statistics, sys, tempfile
import numba, torch
algo, steps, limit = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "limit"
if limit:
    from hppo_uav.threads import limit_threads
    limit_threads(1)
else:
    torch.set_num_threads(1)
sps = []
out = tempfile.mkdtemp(prefix="bench-workers-")
if algo in ("sac", "ddpg"):
    from hppo_uav.learners.baselines import SB3Config, train_sb3
    cfg = SB3Config.for_algo(algo)
    cfg.scenario, cfg.seed, cfg.total_steps = "paper-15", 0, steps
    cfg.learning_starts, cfg.log_every_steps = 2000, 4000
    train_sb3(cfg, out, lambda step, row: sps.append(row["charts/SPS"]))
else:
    from hppo_uav.learners.train import TrainConfig, Trainer
    cfg = TrainConfig(algo=algo, scenario="paper-15", seed=0)
    cfg.total_steps = steps
    Trainer(cfg, out).run(lambda step, row: sps.append(row["charts/SPS"]))
print(json.dumps({"sps": statistics.median(sps[1:]), "numba_threads": numba.get_num_threads()}))
"""


def together(algo: str, steps: int, runs: int, limit: bool) -> list[dict]:
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, algo, str(steps), "limit" if limit else "default"],
                              stdout=subprocess.PIPE, text=True) for _ in range(runs)]
    outs = []
    for p in procs:
        text, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"a benchmark process failed (exit {p.returncode})")
        outs.append(json.loads(text.strip().splitlines()[-1]))
    return outs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=2, help="training processes at once (default 2)")
    p.add_argument("--algos", nargs="+", default=["sac", "ppo"])
    p.add_argument("--steps-sac", type=int, default=24000, help="env steps per SAC / DDPG run")
    p.add_argument("--steps-ppo", type=int, default=131072, help="env steps per PPO / H-PPO run")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    res = {}
    for algo in args.algos:
        steps = args.steps_sac if algo in ("sac", "ddpg") else args.steps_ppo
        default = together(algo, steps, args.runs, limit=False)
        limited = together(algo, steps, args.runs, limit=True)
        d = statistics.median(r["sps"] for r in default)
        lim = statistics.median(r["sps"] for r in limited)
        res[algo] = {"default_sps": d, "default_numba_threads": default[0]["numba_threads"],
                     "limited_sps": lim, "limited_numba_threads": limited[0]["numba_threads"], "ratio": lim / d}
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"{args.runs} training runs at once on paper-15, one torch thread each (env-steps/s, median per run):")
    for algo, r in res.items():
        print(f"  {algo:5s} numba threads {r['default_numba_threads']}: {r['default_sps']:8,.0f}   "
              f"numba threads {r['limited_numba_threads']}: {r['limited_sps']:8,.0f}   ratio {r['ratio']:.2f}x")


if __name__ == "__main__":
    main()
