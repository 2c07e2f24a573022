"""World throughput with every disturbance on, beside the still world, in the same run.

    python benchmarks/bench_disturbances.py [--quick] [--json OUT.json]

For batches of 1, 256 and 1024 envs of paper-15 (8 static + 7 moving threats, six rays) through
``ManeuverVectorEnv.step`` (NEXT_STEP autoreset, random actions): "still" (the default world) and
"all on" (wind 3 m/s with 1 m/s gusts, 10 % ray noise, 10 % dropout, 1 m quantisation, 2 m position
and 2 degree heading noise, a 2-step actuation delay, threat speed +-20 % and heading +-20 degrees),
rounds alternating between the two so both see the same machine; each rate is the median over the
rounds, the ratio the median of the rounds' ratios (all on / still). Rows: the fresh-layout
generator (each reset draws and checks a layout) and one frozen layout (the cost of the world itself).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

BATCHES = (1, 256, 1024)
ALL_ON = {"wind_mps": 3.0, "gust_std_mps": 1.0, "ray_noise_frac": 0.1, "ray_dropout_prob": 0.1,
          "ray_quantum_m": 1.0, "position_noise_m": 2.0, "heading_noise_deg": 2.0, "action_delay_steps": 2,
          "threat_speed_jitter_frac": 0.2, "threat_heading_jitter_deg": 20.0}


def _rate(env, actions, steps: int) -> float:
    t0 = time.perf_counter()
    for k in range(steps):
        env.step(actions[k % len(actions)])
    return steps * env.num_envs / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    import hppo_uav
    from hppo_uav.world.scenario import sample_map

    budget = 60_000 if args.quick else 400_000
    rounds = 3 if args.quick else 21
    scenarios = {"paper-15 generator": "paper-15", "paper-15 fixed map": sample_map(hppo_uav.PRESETS["paper-15"], 0)}
    rows = {}
    print(f"# env-steps/s, median of {rounds} alternating rounds; {os.cpu_count()} CPUs")
    print("| scenario | batch | still | all disturbances on | ratio (median of rounds) |")
    print("|---|---|---|---|---|")
    for name, scenario in scenarios.items():
        for n in BATCHES:
            envs = {"still": hppo_uav.make_vec_env(n, scenario),
                    "all on": hppo_uav.make_vec_env(n, scenario, disturbances=ALL_ON)}
            actions = np.random.default_rng(0).uniform(-1, 1, size=(64, n, 2))
            steps = max(100, budget // n // rounds)
            rates: dict[str, list[float]] = {k: [] for k in envs}
            for env in envs.values():
                env.reset(seed=0)
                _rate(env, actions, 10)  # compile and warm up
            for _ in range(rounds):
                for key, env in envs.items():
                    rates[key].append(_rate(env, actions, steps))
            still, on = statistics.median(rates["still"]), statistics.median(rates["all on"])
            # each round's ratio compares two runs made moments apart: robust to a machine whose load drifts
            ratio = statistics.median(b / a for a, b in zip(rates["still"], rates["all on"], strict=True))
            rows[f"{name} / {n}"] = {"still": still, "all_on": on, "ratio": ratio}
            print(f"| {name} | {n} | {still / 1e6:.3f} M | {on / 1e6:.3f} M | {ratio:.2f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"all_on": ALL_ON, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
