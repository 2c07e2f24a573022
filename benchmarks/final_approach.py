"""How flights end near the target: closest approach, loitering and what each ending was paid.

    python benchmarks/final_approach.py POLICY [POLICY ...] [--scenario paper-5] [--episodes 200]
        [--split validation] [--png OUT.png] [--json OUT.json]

Each POLICY (a run folder, a policy file or a shipped name) flies the same ``--episodes`` scenarios
of ``--split`` (validation by default: seeds from hppo_uav.evaluation.VALIDATION_SEED_BASE, never the
test set), deterministically. Per policy and way of ending, the table gives the flights' medians of:
the closest approach to the target, the mean distance to it over the last 100 steps (a flight that
circles the target keeps it), the target's distance to the nearest arena border, the steps flown,
and the mean of each weighted reward term summed over a flight (what that ending was paid).
``--png`` draws the first flight of the first policy that timed out (else its first flight).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.errors import UserError
from hppo_uav.evaluation import SEED_BASES
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.rollout import fly
from hppo_uav.viz.render import save_png
from hppo_uav.world.config import TERM_NAMES


def approach_stats(policy_ref: str, scenario: str, episodes: int, split: str):
    """Per-flight figures of one policy, and the first timed-out flight (or the first flight)."""
    from hppo_uav.learners import policy_path  # a shipped name (paper-5) as its file, as evaluate takes it

    policy = TrainedPolicy.load(policy_path(policy_ref))
    env = ManeuverEnv(scenario, config=policy.world)
    rows, shown = [], None
    for ep in range(episodes):
        flight = fly(env, policy, seed=SEED_BASES[split] + ep)
        d = np.hypot(*(flight.positions_m - flight.target_xy_m).T)
        tx, ty = flight.target_xy_m
        pay = flight.reward_terms * flight.reward_weights  # (T, 5) weighted terms
        paid = {n: float(v) for n, v in zip(TERM_NAMES, pay.sum(0), strict=True)}
        rows.append({"event": flight.event, "closest_m": float(d.min()), "last100_m": float(d[-100:].mean()),
                     "target_to_border_m": float(min(tx, ty, flight.arena_length_m - tx, flight.arena_width_m - ty)),
                     "steps": int(len(flight.rewards)), **paid})
        if shown is None or (shown.event != "timeout" and flight.event == "timeout"):
            shown = flight
    return rows, shown


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policies", nargs="+")
    p.add_argument("--scenario", default="paper-5")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--split", choices=list(SEED_BASES), default="validation")
    p.add_argument("--png", default=None)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.episodes < 1:
        print(f"final_approach: --episodes must be >= 1, got {args.episodes}", file=sys.stderr)
        sys.exit(2)
    out: dict[str, list[dict]] = {}
    first_shown = None
    try:
        for ref in args.policies:
            rows, shown = approach_stats(ref, args.scenario, args.episodes, args.split)
            out[ref] = rows
            first_shown = first_shown or shown
    except UserError as e:
        print(f"final_approach: {e}", file=sys.stderr)
        sys.exit(2)
    print(f"{args.scenario}, {args.episodes} {args.split} scenarios per policy; medians over the flights of each "
          "ending, and the mean of each weighted reward term summed over a flight\n")
    print("| policy | ending | flights | closest to target m | mean distance, last 100 steps m | target to border m "
          "| steps | " + " | ".join(TERM_NAMES) + " |")
    print("|---|---|---|---|---|---|---|" + "---|" * len(TERM_NAMES))
    for ref, rows in out.items():
        for event in ("arrival", "timeout", "collision", "out_of_bounds"):
            sel = [r for r in rows if r["event"] == event]
            if not sel:
                continue
            med = {k: float(np.median([r[k] for r in sel])) for k in ("closest_m", "last100_m", "target_to_border_m",
                                                                      "steps")}
            pay = " | ".join(f"{np.mean([r[n] for r in sel]):.1f}" for n in TERM_NAMES)
            print(f"| {Path(ref).name or ref} | {event} | {len(sel)} | {med['closest_m']:.0f} | "
                  f"{med['last100_m']:.0f} | {med['target_to_border_m']:.0f} | {med['steps']:.0f} | {pay} |")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    if args.png and first_shown is not None:
        print(f"\n{args.png}: {first_shown.event} flight of {args.policies[0]}")
        save_png(first_shown, args.png)


if __name__ == "__main__":
    main()
