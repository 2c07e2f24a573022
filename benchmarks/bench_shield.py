"""Decision time of a policy behind the safety shield, beside the same policy alone.

    python benchmarks/bench_shield.py [--policy paper-5] [--episodes 40] [--against REV] [--json OUT]

Flies the same validation episodes (seeds from 2^33, as ``evaluate --split validation``) four
ways, interleaved episode by episode so that all see the same load: the policy alone; behind the
shield with the earlier default (the hold check, 8 steps), looking the controller's action ahead
first and the grid of 27 constant actions only when it is vetoed; the same shield flying the
whole grid at every decision (as it did before; the same choices, so the same flights); and the
shield at today's default (the recovery check, 16 steps). Prints the median decision time of each
in microseconds, the ratios to the policy alone, the share of decisions each shield replaced, its
arrivals, and checks that both hold-8 shields flew the same flights. ``--against REV`` adds a fifth
way, interleaved with the others: the default shield as ``controllers/shield.py`` was at that commit
(the rest of the package today's), and checks that it flies the same flights as today's.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", default="paper-5", help="a shipped policy's name, a run folder or a policy file")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--against", default=None, help="an earlier commit whose default shield to time beside today's")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()

    from hppo_uav.controllers.shield import Shield, ShieldConfig
    from hppo_uav.evaluation import SEED_BASES, policy_env
    from hppo_uav.learners import policy_path
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.rollout import fly
    from hppo_uav.threads import limit_threads

    limit_threads(1)
    source = policy_path(args.policy)
    ways = {}
    settings = {"hold 8": ShieldConfig(horizon_steps=8, recover=False),
                "hold 8, whole grid": ShieldConfig(horizon_steps=8, recover=False),
                "recover 16 (default)": ShieldConfig()}
    shields = dict.fromkeys(settings, Shield)
    if args.against:
        from module_at_rev import module_at

        at = f"recover 16 (default), at {args.against}"
        settings[at] = ShieldConfig()
        shields[at] = module_at(args.against, "src/hppo_uav/controllers/shield.py", "shield_at_rev").Shield
    for name in ("alone", *settings):
        policy = TrainedPolicy.load(source)
        env = policy_env(policy, None)
        ctl = policy if name == "alone" else shields[name](policy, env, settings[name])
        if name == "hold 8, whole grid":
            ctl.grid_always = True
        ways[name] = {"env": env, "ctl": ctl, "times": [], "events": [], "lengths": []}
    base = SEED_BASES["validation"]
    for name in settings:  # compile the look-aheads first
        fly(ways[name]["env"], ways[name]["ctl"], seed=base)
        ways[name]["ctl"].interventions = ways[name]["ctl"].decisions = 0
    for j in range(args.episodes):
        for w in ways.values():
            flight = fly(w["env"], w["ctl"], seed=base + j, decision_times=w["times"])
            w["events"].append(flight.event)
            w["lengths"].append(round(flight.path_length_m, 6))
    alone = float(np.median(ways["alone"]["times"]) * 1e6)
    out = {"policy": str(args.policy), "episodes": args.episodes,
           "same_flights": ways["hold 8"]["events"] == ways["hold 8, whole grid"]["events"]
           and ways["hold 8"]["lengths"] == ways["hold 8, whole grid"]["lengths"],
           "median_us": {}, "ratio_to_alone": {}, "arrived": {}, "interventions_per_100_decisions": {}}
    for name, w in ways.items():
        us = float(np.median(w["times"]) * 1e6)
        out["median_us"][name] = round(us, 1)
        out["ratio_to_alone"][name] = round(us / alone, 2)
        out["arrived"][name] = arrived = sum(e == "arrival" for e in w["events"])
        line = (f"{name:>22}: median {us:7.1f} us per decision ({us / alone:4.2f}x alone), "
                f"{arrived}/{args.episodes} arrived, {len(w['times'])} decisions")
        if name != "alone":
            c = w["ctl"]
            out["interventions_per_100_decisions"][name] = share = round(100 * c.interventions / c.decisions, 1)
            line += f", {share} of 100 replaced"
        print(line)
    print(f"both hold-8 shields flew the same flights: {out['same_flights']}")
    if args.against:
        today, before = ways["recover 16 (default)"], ways[at]
        out["against"] = args.against
        out["same_flights_as_against"] = same = (today["events"] == before["events"]
                                                  and today["lengths"] == before["lengths"])
        out["today_over_against"] = ratio = round(out["median_us"]["recover 16 (default)"] / out["median_us"][at], 3)
        print(f"today's default shield / {args.against}'s: {ratio:.3f}; the same flights: {same}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
