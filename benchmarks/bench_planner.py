"""Planning time of the full-knowledge planner: per scenario, and replanning from mid-flight states.

    python benchmarks/bench_planner.py                 # 200 paper-15 test scenarios, 200 replans
    python benchmarks/bench_planner.py --scenarios 50  # quicker

1. Plan from the start of the first N test scenarios of paper-15 (test seeds 2^32 ..): median,
   mean and max wall seconds per scenario, and the outcome counts.
2. Replan from N mid-flight states: in test scenario j the reactive controller flies a random
   number of steps (5-150; the states a learner would visit, off any plan), then the planner plans
   from there with the threats' remaining motion, as a teacher labelling states would.
3. The fixed maps of scenarios/ (the maze family included): plan time and outcome.

Numba compiles the planner on the first call: the searches and the tree are each run once first,
untimed (the figures exclude JIT compile time). The machine is shared, so each figure is printed with the load average
at the start and the end; compare figures only from one run. Each plan's CPU time (the process's,
``time.process_time``; the planner runs on one thread) is printed beside its wall time: on a
loaded machine it is the time the plan would take on an idle core.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections import Counter
from pathlib import Path

import numpy as np

from hppo_uav.controllers.greedy import GreedyAvoidController
from hppo_uav.controllers.planner import Planner, PlannerConfig
from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.evaluation import TEST_SEED_BASE

ROOT = Path(__file__).resolve().parents[1]


def _planner(env: ManeuverEnv) -> Planner:
    arena = env.scenario.arena
    return Planner(env.config, (arena.length_m, arena.width_m))


def _compile(env: ManeuverEnv) -> None:
    """Plan once from env's state with the default settings and once with a one-expansion search,
    so that the space-time tree runs too: every compiled function is compiled (not timed)."""
    arena = env.scenario.arena
    _planner(env).plan_env(env)
    Planner(env.config, (arena.length_m, arena.width_m),
            PlannerConfig(searches=((1.5, 1, False, 10.0),), tree_extensions=10, tree_restarts=1)).plan_env(env)


def _stats(times: list[float]) -> str:
    ms = [1e3 * t for t in times]
    return f"median {statistics.median(ms):.1f} ms, mean {statistics.fmean(ms):.1f} ms, max {max(ms):.0f} ms"


def _line(name: str, times: list[tuple[float, float]], outcomes: Counter) -> str:
    """Wall and CPU times, then the outcome counts (the budgets decide them, so they are the same
    on any machine; "clock stopped" counts the plans the wall-clock safety net ended)."""
    return (f"{name}: n = {len(times)}, wall {_stats([w for w, _ in times])}; CPU {_stats([c for _, c in times])}; "
            + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())))


def _timed(planner: Planner, env: ManeuverEnv):
    """Plan from the env's state: the plan and its (wall, CPU) seconds."""
    w, c = time.perf_counter(), time.process_time()
    plan = planner.plan_env(env)
    return plan, (time.perf_counter() - w, time.process_time() - c)


def from_start(preset: str, n: int) -> tuple[list[tuple[float, float]], Counter]:
    env = ManeuverEnv(preset)
    planner = _planner(env)
    env.reset(seed=0)
    _compile(env)
    times, outcomes = [], Counter()
    for j in range(n):
        env.reset(seed=TEST_SEED_BASE + j)
        plan, t = _timed(planner, env)
        times.append(t)
        outcomes[plan.status] += 1
        outcomes["clock stopped"] += plan.clock_stopped
        outcomes["solved by the tree"] += plan.method == "tree"
    return times, outcomes


def mid_flight(preset: str, n: int) -> tuple[list[tuple[float, float]], Counter]:
    env = ManeuverEnv(preset)
    planner = _planner(env)
    reactive = GreedyAvoidController(env.config)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    _compile(env)
    times, outcomes = [], Counter()
    j = 0
    while len(times) < n:
        obs, _ = env.reset(seed=TEST_SEED_BASE + j)
        j += 1
        alive = True
        for _ in range(int(rng.integers(5, 151))):
            obs, _, terminated, truncated, _ = env.step(reactive(obs[None, :])[0])
            if terminated or truncated:
                alive = False
                break
        if not alive:  # the flight ended before the state was drawn: next scenario
            continue
        plan, t = _timed(planner, env)
        times.append(t)
        outcomes[plan.status] += 1
        outcomes["clock stopped"] += plan.clock_stopped
        outcomes["solved by the tree"] += plan.method == "tree"
    return times, outcomes


def fixed_maps() -> list[str]:
    lines = []
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        env = ManeuverEnv(str(path))
        if not hasattr(env.scenario, "start_xy_m"):
            continue
        planner = _planner(env)
        env.reset()
        planner.plan_env(env)  # compile / warm
        env.reset()
        plan, (_, cpu) = _timed(planner, env)
        lines.append(f"  {path.stem}: {plan.status}, {1e3 * plan.compute_s:.1f} ms ({1e3 * cpu:.1f} ms CPU), "
                     f"{plan.expansions} expansions"
                     + (f", {plan.length_m:.0f} m" if plan.found else ""))
    return lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", type=int, default=200, help="test scenarios (and replans) of paper-15")
    args = p.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    times, outcomes = from_start("paper-15", args.scenarios)
    print(_line("paper-15, plan from the start", times, outcomes), flush=True)
    times, outcomes = mid_flight("paper-15", args.scenarios)
    print(_line("paper-15, replan from a mid-flight state", times, outcomes), flush=True)
    print("fixed maps of scenarios/:")
    print("\n".join(fixed_maps()))
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
