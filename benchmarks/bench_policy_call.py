"""One decision for one UAV with the numpy controller, today's code against an earlier commit's.

    python benchmarks/bench_policy_call.py [--against REV] [--policy general] [--rounds 20]
        [--decisions 500] [--json OUT.json]

Loads ``src/hppo_uav/learners/policy.py`` as it was at ``--against`` (``git show``) beside today's
module, both on the same policy file, and times ``TrainedPolicy.__call__`` on a batch of one,
interleaved round by round (the machine's speed varies from minute to minute; a ratio from one run
is what to quote). Each round flies ``--decisions`` calls of each on the observations of one real
flight; the medians are over every call. It also checks that the two give the same actions, bit for
bit, on those observations.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from module_at_rev import module_at


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--against", default="HEAD",
                        help="the earlier commit (default HEAD: the working tree's change)")
    parser.add_argument("--policy", default="general", help="shipped name, run folder or policy file")
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--decisions", type=int, default=500)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()

    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.learners import policy_path
    from hppo_uav.learners.policy import TrainedPolicy

    source = policy_path(args.policy)
    new = TrainedPolicy.load(source)
    old = module_at(args.against, "src/hppo_uav/learners/policy.py", "policy_at_rev").TrainedPolicy.load(source)
    env = ManeuverEnv(new.scenario if new.scenario in ("paper-5", "paper-10", "paper-15") else "paper-5",
                      config=new.world)
    obs, _ = env.reset(seed=0)
    new.reset()
    observations = []
    while len(observations) < args.decisions:
        observations.append(obs.astype(np.float64))
        obs, _, term, trunc, _ = env.step(new(obs[None, :])[0])
        if term or trunc:
            obs, _ = env.reset(seed=len(observations))
            new.reset()
    times: dict[str, list[float]] = {"today": [], args.against: []}
    actions: dict[str, np.ndarray] = {}
    for rnd in range(args.rounds + 1):  # round 0 warms up
        for name, ctl in (("today", new), (args.against, old)) if rnd % 2 else ((args.against, old), ("today", new)):
            ctl.reset()
            out = []
            for o in observations:
                t0 = time.perf_counter()
                a = ctl(o)
                t1 = time.perf_counter()
                out.append(a)
                if rnd:
                    times[name].append(t1 - t0)
            actions[name] = np.concatenate(out)
    same = bool(np.array_equal(actions["today"], actions[args.against]))
    medians = {k: 1e6 * statistics.median(v) for k, v in times.items()}
    ratio = medians[args.against] / medians["today"]
    print(f"{new.describe()}; {args.rounds} rounds x {len(observations)} decisions each, batch 1")
    for k, us in medians.items():
        print(f"  {k:10s} median {us:6.1f} µs per decision")
    print(f"  {args.against} / today: {ratio:.2f}; the same actions: {same}")
    if args.json:
        Path(args.json).write_text(json.dumps({"policy": str(args.policy), "against": args.against,
                                               "median_us": medians, "ratio": ratio, "same_actions": same,
                                               "python": sys.version.split()[0]}, indent=1))
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
