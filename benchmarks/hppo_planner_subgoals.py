"""Can H-PPO's hierarchy carry what its high level lacks? Its low level steered by the planner's sub-goals.

    python benchmarks/hppo_planner_subgoals.py [--policy paper-5] [--scenario S] [--episodes 200]
        [--margin M ...] [--json OUT]
    python benchmarks/hppo_planner_subgoals.py --table OUT.json ...   # the docs' table from the records

A diagnostic of the teacher-supervised high level (docs/teacher.md): an H-PPO policy flies the same
validation scenarios (seeds from 2^33, as ``evaluate --split validation``) twice:

- **its own high level** (the policy as shipped);
- **the planner's sub-goals**: wherever the policy would choose a sub-goal (every M steps, or on
  reaching one), the full-knowledge planner plans from the env's true state, the plan's first M
  actions are flown in a copy of the env, and the sub-goal is where that flight ends (the target
  where the plan ends sooner), given to the low level through the high level's own action space
  (``SubgoalGeometry.action_for``), exactly what the teacher taught the high level to output.
  Without a plan the policy's own high level decides. ``--margin M`` plans around threats grown by
  M metres first (the teacher's ``plan_with_margin``: the true threats where that finds no plan),
  one flight set per margin.

The low level is the policy's in both. If the second way arrives far more often, the hierarchy can
carry the planner's knowledge and the high level's learning is what falls short; if not, the low
level cannot follow such sub-goals and a better high level would not help. Prints both success
rates with their events, and the share of sub-goals the planner supplied.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


class PlannerHighLevel:
    """A stand-in for an H-PPO policy's high-level actor: the action of the planner's sub-goal."""

    def __init__(self, env, policy, own_high, margin_m: float = 0.0) -> None:
        from gymnasium.vector import AutoresetMode

        from hppo_uav.controllers.planner import Planner
        from hppo_uav.envs.vector import ManeuverVectorEnv

        arena = env.scenario.arena
        self.env, self.policy, self.own, self.margin_m = env, policy, own_high, margin_m
        self.planner = Planner(env.config, (arena.length_m, arena.width_m))
        self.sim = ManeuverVectorEnv(1, env.batch.scenario, env.batch.config, autoreset_mode=AutoresetMode.DISABLED)
        self.planned = self.asked = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.asked += 1
        from hppo_uav.learners.teacher import plan_with_margin

        plan = plan_with_margin(self.planner, self.env, self.margin_m)
        if not plan.found:
            return self.own(obs)
        self.planned += 1
        geo = self.policy.geometry
        sim = self.sim
        sim.set_state(*self.env.batch.get_state())
        goal = geo.state(obs)[3]  # the target, where the plan ends within the interval
        for action in plan.actions[:geo.cfg.interval]:
            _, _, terminated, truncated, _ = sim.step(action[None, :])
            if terminated[0] or truncated[0]:
                break
        else:
            goal = sim.pos[:1].copy()
        return geo.action_for(obs, goal)


def table(paths: list[str]) -> str:
    """The markdown table of one or more ``--json`` records: a row per way of choosing sub-goals."""
    from hppo_uav.errors import UserError
    from hppo_uav.stats import wilson_interval

    lines = ["| preset (commit) | sub-goals from | success % (Wilson 95% CI) | collision / out of bounds / timeout of "
             "the flights | planner's share of the sub-goals |", "|---|---|---|---|---|"]
    for path in paths:
        try:
            with open(path) as f:
                rec = json.load(f)
            n = rec["episodes"]
            if not isinstance(n, int) or n < 1:
                raise ValueError("episodes must be a whole number >= 1")
            rows = [(way, row) for way, row in rec.items() if isinstance(row, dict)]
            for way, row in rows:
                ev = row["events"]
                lo, hi = wilson_interval(ev.get("arrival", 0), n)
                share = (f"{row['subgoals_from_the_planner']} of {row['subgoals_chosen']}"
                         if "subgoals_chosen" in row else "-")
                lines.append(f"| {rec['scenario']} ({rec['commit']}) | {way} | {100 * row['success_rate']:.1f} "
                             f"({100 * lo:.1f}-{100 * hi:.1f}) | {ev.get('collision', 0)} / "
                             f"{ev.get('out_of_bounds', 0)} / {ev.get('timeout', 0)} of {n} | {share} |")
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise UserError(f"--table: {path}: not a record of this benchmark ({exc})") from None
    return "\n".join(lines)


def run(args: argparse.Namespace) -> None:
    """Fly the flight sets (or print the table); bad input raises UserError before anything is written."""
    from hppo_uav.errors import UserError

    if args.table:
        print(table(args.table))
        return
    if args.episodes < 1:
        raise UserError(f"--episodes: {args.episodes}: must be >= 1")
    if any(not m >= 0 for m in args.margin):
        raise UserError("--margin: every margin must be >= 0 metres")
    if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        raise UserError(f"--json: {args.json}: its folder does not exist")

    from hppo_uav.evaluation import SEED_BASES, policy_env
    from hppo_uav.learners import policy_path
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.learners.train import git_commit
    from hppo_uav.rollout import fly
    from hppo_uav.threads import limit_threads

    limit_threads(1)
    source = policy_path(args.policy)
    if not TrainedPolicy.load(source).hier:
        raise UserError(f"{args.policy}: not an H-PPO policy (it has no high level)")
    out = {"policy": str(args.policy), "episodes": args.episodes, "split": "validation", "commit": git_commit()}
    base = SEED_BASES["validation"]
    ways = [("own high level", None)] + [(f"planner's sub-goals, margin {m:g} m", m) for m in args.margin]
    for way, margin in ways:
        policy = TrainedPolicy.load(source)
        env = policy_env(policy, args.scenario)
        stand_in = None
        if margin is not None:
            stand_in = policy.high = PlannerHighLevel(env, policy, policy.high, margin)
        events: dict[str, int] = {}
        t0 = time.perf_counter()
        for j in range(args.episodes):
            event = fly(env, policy, seed=base + j).event
            events[event] = events.get(event, 0) + 1
        row = {"success_rate": events.get("arrival", 0) / args.episodes, "events": events,
               "seconds": round(time.perf_counter() - t0, 1)}
        if stand_in is not None:
            row["subgoals_from_the_planner"] = stand_in.planned
            row["subgoals_chosen"] = stand_in.asked
        out[way] = row
        extra = (f"; the planner supplied {stand_in.planned} of {stand_in.asked} sub-goals"
                 if stand_in is not None else "")
        print(f"{way}: {100 * row['success_rate']:.1f} % of {args.episodes} ({events}){extra}", flush=True)
    out["scenario"] = env.scenario.name
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", default="paper-5", help="an H-PPO policy: a shipped name, run folder or file")
    parser.add_argument("--scenario", default=None, help="preset or YAML (default: the policy's own)")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--margin", type=float, nargs="+", default=[0.0],
                        help="plan around threats grown by this many metres (one flight set per value)")
    parser.add_argument("--json", default=None)
    parser.add_argument("--table", nargs="+", default=None, metavar="JSON",
                        help="print the markdown table of these --json records and exit")
    args = parser.parse_args()
    from hppo_uav.errors import UserError

    try:
        run(args)
    except UserError as exc:  # bad input: one line, exit 2, nothing written
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
