"""What a DAgger relabel costs: the planner replanning from the states a cloned student visits.

    python benchmarks/bench_teacher_replans.py RUN/teacher/student-0-policy.json [--layouts 6] [--every 4]

Flies the student (its deterministic action) on training layouts (``teacher.layout_seeds``) and at
every ``--every``-th state replans from there twice: with the full planner (its three searches) and
with the relabelling search of ``learners/teacher.py`` (the first search alone, ``--expansions``
2,000 by default). Prints the median, mean and maximum planning time of each and their outcomes.
Also checks the planner's own flights' closest approach to a threat edge on four layouts
(``clearance_m`` of the world, replaying the labels): how close the teacher flies.
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np
from gymnasium.vector import AutoresetMode

from hppo_uav.controllers.planner import Planner, PlannerConfig
from hppo_uav.envs.vector import ManeuverVectorEnv
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.learners.teacher import fly_and_label, layout_seeds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("student")
    ap.add_argument("--layouts", type=int, default=6)
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--expansions", type=int, default=2000)
    args = ap.parse_args()
    student = TrainedPolicy.load(args.student)
    env = ManeuverVectorEnv(1, student.scenario, student.world, autoreset_mode=AutoresetMode.DISABLED)
    arena = (env.scenario.arena.length_m, env.scenario.arena.width_m)
    planners = {"full planner": Planner(env.config, arena),
                f"first search, {args.expansions} expansions": Planner(
                    env.config, arena, PlannerConfig(searches=((1.5, args.expansions, False, 10.0),)))}
    times: dict[str, list[float]] = {k: [] for k in planners}
    outcomes: dict[str, list[str]] = {k: [] for k in planners}
    single = SimpleNamespace(batch=env)
    for seed in layout_seeds(9, 5, 0, args.layouts):
        obs, _ = env.reset(seed=[seed])
        student.reset()
        for t in range(env.config.max_steps):
            if t % args.every == 0:
                for name, planner in planners.items():
                    t0 = time.perf_counter()
                    plan = planner.plan_env(single)
                    times[name].append(time.perf_counter() - t0)
                    outcomes[name].append(plan.status)
            obs, _, term, trunc, _ = env.step(student(obs).astype(np.float64))
            if term[0] or trunc[0]:
                break
    for name in planners:
        ms = np.array(times[name]) * 1e3
        counts = {s: outcomes[name].count(s) for s in sorted(set(outcomes[name]))}
        print(f"{name}: {len(ms)} replans, median {np.median(ms):.1f} ms, mean {ms.mean():.1f} ms, "
              f"max {ms.max():.0f} ms; {counts}")
    job = {"scenario": student.scenario, "world": {}, "steps": 100_000, "beta": 1.0, "label_every": 1,
           "student": None, "seeds": layout_seeds(3, 0, 0, 4)}
    part = fly_and_label(job)
    row, closest = 0, []
    for seed in job["seeds"]:
        env.reset(seed=[seed])
        c = np.inf
        while True:
            _, _, term, trunc, info = env.step(part["actions"][row][None].astype(np.float64))
            row += 1
            c = min(c, float(info["clearance_m"][0]))
            if term[0] or trunc[0]:
                break
        closest.append(round(c, 1))
    print(f"the planner's own flights on layout_seeds(3, 0, 0, 4): closest approach to a threat edge {closest} m")


if __name__ == "__main__":
    main()
