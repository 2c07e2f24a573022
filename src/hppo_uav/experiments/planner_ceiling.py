"""Is the planner a ceiling? Plan the 1,000 test scenarios of each preset and compare, episode by
episode, with every committed run of the other controllers on the same scenarios.

    nice -n 5 python -m hppo_uav.experiments.planner_ceiling --out results/planner
    python -m hppo_uav.experiments.planner_ceiling --out results/planner --summarize
    python -m hppo_uav.experiments.planner_ceiling --out results/planner --diagnose   # what defeats it

For each preset: the planner controller is tested by ``evaluate`` on test seeds 2^32 .. 2^32 + 999
(exactly as ``hppo-uav evaluate --algo planner`` does), and its outcome counts (solved, unsolvable,
not found) get 95% Wilson intervals. Against ``results/paper-first-defaults/records/*/eval.json`` and
``results/paper-first-tuning/records/*/eval.json`` (H-PPO, PPO, SAC, DDPG and the reactive controller, every seed
of both grids; runs of another world, the V_max sweep, left out) it counts the scenarios some
controller arrives on and the planner has no plan for (the target is zero), and what its fallback
flew there; ``--summarize`` adds each method's optimality gap (over the first grid's runs) on every
scenario both solved.
Writes ``OUT/ceiling_PRESET.json`` per preset (resumable: a finished preset is not run again).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

PRESETS = ("paper-5", "paper-10", "paper-15")
EPISODES = 1000
RESULTS = Path(__file__).resolve().parents[3] / "results"
RECORDS = RESULTS / "paper-first-defaults" / "records"
"""The first grid's runs: the optimality gaps are read over them."""
TUNED_RECORDS = RESULTS / "paper-first-tuning" / "records"
"""The first tuning's grid: its runs join the ceiling check (those it carried over unchanged
from the first grid, SAC's and DDPG's, are not counted twice)."""


def _plan_preset(job: tuple[str, str, int]) -> dict[str, Any]:
    from hppo_uav.controllers.planner import PlannerController
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE, evaluate
    from hppo_uav.threads import limit_threads

    preset, out, episodes = job
    limit_threads(1)
    env = ManeuverEnv(preset)
    ctl = PlannerController(env)
    t0 = time.perf_counter()
    res = evaluate(env, ctl, episodes, seed=TEST_SEED_BASE)
    record = {"scenario": preset, "episodes": episodes, "eval_s": time.perf_counter() - t0, **res.as_dict(),
              "planner": ctl.summary()}
    path = Path(out) / f"planner_{preset}.json"
    path.write_text(json.dumps(record) + "\n")
    return record


def _records(preset: str, folder: Path = RECORDS) -> dict[str, dict]:
    """Run name -> eval.json of the committed runs on this preset in the default world."""
    out = {}
    for p in sorted(folder.glob("*/eval.json")):
        r = json.loads(p.read_text())
        if r.get("scenario") != preset or "vmax" in p.parent.name or r.get("algo") == "planner":
            continue
        out[p.parent.name] = r
    return out


def _all_records(preset: str) -> dict[str, dict]:
    """The first grid's runs and the tuned grid's ("tuned/NAME"), less the tuned grid's copies of
    first-grid runs (the same episodes)."""
    out = _records(preset)
    for name, r in _records(preset, TUNED_RECORDS).items():
        if name not in out or out[name]["per_episode"] != r["per_episode"]:
            out[f"tuned/{name}"] = r
    return out


def compare(planner: dict, records: dict[str, dict]) -> dict[str, Any]:
    """The planner's outcome shares, and the scenarios it has no plan for that others arrive on."""
    from hppo_uav.stats import wilson_interval

    n = planner["episodes"]
    status = planner["planner"]["status"]
    shares = {}
    for outcome in ("solved", "unsolvable", "not found"):
        k = sum(s == outcome for s in status)
        lo, hi = wilson_interval(k, n)
        shares[outcome] = {"count": k, "pct": 100 * k / n, "ci95": [100 * lo, 100 * hi]}
    missed = []
    fallback = planner["planner"]["fallback"]
    for j in range(n):
        arrived = [name for name, r in records.items() if r["per_episode"]["event"][j] == "arrival"]
        if arrived and status[j] != "solved":
            missed.append({"test_seed": j, "planner": status[j], "fallback": fallback[j],
                           "planner_flight": planner["per_episode"]["event"][j], "arrived": arrived})
    return {"shares": shares, "compared_runs": sorted(records), "missed": missed,
            "arrival_flights": planner["events"]["arrival"],
            "methods": planner["planner"]["methods"], "fallbacks": planner["planner"]["fallbacks"],
            "fallback_arrived": planner["planner"]["fallback_arrived"],
            "clock_stopped": planner["planner"]["clock_stopped"],
            "compute_ms": {k: planner["planner"][f"compute_ms_{k}"] for k in ("median", "mean", "max")}}


def gap_over_planner(planner_per_episode: dict[str, list], records: dict[str, dict]) -> dict[str, dict]:
    """Each method's path length over the planner's on every scenario both solved (the planner with
    a plan, not on its reactive fallback; the method arrived): per method, the mean over its runs and
    the 95% CI over runs."""
    from hppo_uav.evaluation import optimality_gap
    from hppo_uav.stats import mean_ci95

    solved = [s == "solved" for s in planner_per_episode["status"]]
    gaps: dict[str, list[float]] = {}
    for r in records.values():
        gaps.setdefault(r["algo"], []).append(
            optimality_gap(r["per_episode"], planner_per_episode, solved)["excess_length_pct"])
    out = {}
    for algo, values in gaps.items():
        m, lo, hi = mean_ci95(values) if len(values) > 1 else (values[0], math.nan, math.nan)
        out[algo] = {"runs": len(values), "excess_length_pct": m, "ci95_over_runs": [lo, hi]}
    return out


def diagnose(out: Path, preset: str, pictures: int = 0) -> str:
    """What the scenarios without a plan have in common: planned again with the moving threats
    left out, and how long a moving threat covers the target (its edge within the arrival radius
    of the target) during the 600 steps. Each is also planned again as it is, to check that the
    expansion budgets, not the wall-clock safety net, ended its searches, and its CPU time taken (the
    slowest plans are these, which run every budget to its end). The first ``pictures`` of
    them are drawn as the planner controller flies them (OUT/no-plan-PRESET-test-J.png)."""
    import numpy as np

    from hppo_uav.controllers.planner import Planner, PlannerController, threat_track
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_png

    c = json.loads((out / f"ceiling_{preset}.json").read_text())
    unsolved = [j for j, s in enumerate(c["planner_per_episode"]["status"]) if s != "solved"]
    env = ManeuverEnv(preset)
    arena = env.scenario.arena
    planner = Planner(env.config, (arena.length_m, arena.width_m))
    static_solved, covered, largest, full_budget, clock_stopped, cpu_s = 0, [], [], 0, 0, []
    for j in unsolved[:pictures]:
        save_png(fly(env, PlannerController(env), seed=TEST_SEED_BASE + j), out / f"no-plan-{preset}-test-{j}.png")
    for j in unsolved:
        env.reset(seed=TEST_SEED_BASE + j)
        b = env.batch
        moving = b.threat_vel[0].any(axis=1)
        radius = np.where(moving, 0.0, b.threat_radius[0])
        cpu = time.process_time()
        again = planner.plan_env(env)
        cpu_s.append(time.process_time() - cpu)
        full_budget += again.status == "not found" and not again.clock_stopped
        clock_stopped += again.clock_stopped
        static_solved += planner.plan(b.pos[0], b.speed[0], b.heading[0], b.target[0], b.threat_pos[0],
                                      b.threat_vel[0], radius).found
        track, _ = threat_track(b.threat_pos[0].copy(), b.threat_vel[0].copy(), b.threat_radius[0].copy(),
                                 planner.params, env.config.max_steps)
        edge = np.hypot(track[:, :, 0] - b.target[0, 0], track[:, :, 1] - b.target[0, 1]) - b.threat_radius[0]
        covered.append(int((edge[:, moving] < env.config.arrival_radius_m).any(axis=1).sum()))
        largest.append(float(b.threat_radius[0][moving].max()) if moving.any() else 0.0)
    n = len(unsolved)
    hit = [x for x in covered if x > 0]
    return (f"{preset}: {n} scenarios without a plan; {static_solved} of them solved with the moving threats left "
            f"out; in {len(hit)} a moving threat covers the target for {min(hit, default=0)}-{max(hit, default=0)} "
            f"of the {env.config.max_steps} steps; their largest moving threat: median radius "
            f"{np.median(largest) if largest else math.nan:.0f} m; planned again as they are, {full_budget} ended "
            f"without a plan when their budgets of expansions and tree extensions ran out, {clock_stopped} were "
            f"stopped by the clock; CPU seconds of those plans: median {np.median(cpu_s) if cpu_s else math.nan:.2f}, "
            f"max {max(cpu_s, default=math.nan):.2f}")


def summarize(out: Path) -> str:
    lines = ["| preset | solved % (95% CI) | of them by the tree | unsolvable % (95% CI) | not found % (95% CI) | "
             "not found, the fallback arrives | planner flights arrived | scenarios another run arrives on and the "
             "planner has no plan for (of them, its fallback's flight does not arrive either) | "
             "plan time median / mean / max ms |",
             "|---|---|---|---|---|---|---|---|---|"]
    gap_lines = ["| preset | " + " | ".join(("hppo", "ppo", "sac", "ddpg", "reactive")) + " |", "|---|" + "---|" * 5]
    for preset in PRESETS:
        path = out / f"ceiling_{preset}.json"
        if not path.exists():
            continue
        c = json.loads(path.read_text())
        s = c["shares"]
        cells = [f"{s[o]['pct']:.1f} ({s[o]['ci95'][0]:.1f}-{s[o]['ci95'][1]:.1f})" for o in ("solved", "unsolvable",
                                                                                         "not found")]
        ms = c["compute_ms"]
        gaps = gap_over_planner(c["planner_per_episode"], _records(preset))
        cells.insert(1, str(c.get("methods", {}).get("tree", "")))
        cells.insert(4, str(c.get("fallback_arrived", "")))
        lines.append(f"| {preset} | " + " | ".join(cells) + f" | {c['arrival_flights']} | {len(c['missed'])} "
                     f"({sum(m['planner_flight'] != 'arrival' for m in c['missed'])}) | "
                     f"{ms['median']:.0f} / {ms['mean']:.0f} / {ms['max']:.0f} |")
        row = []
        for algo in ("hppo", "ppo", "sac", "ddpg", "reactive"):
            g = gaps.get(algo)
            if g is None:
                row.append("")
            elif g["runs"] > 1:
                row.append(f"{g['excess_length_pct']:+.1f} ({g['ci95_over_runs'][0]:+.1f} to "
                           f"{g['ci95_over_runs'][1]:+.1f}), {g['runs']} runs")
            else:
                row.append(f"{g['excess_length_pct']:+.1f}, 1 run")
        gap_lines.append(f"| {preset} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n\nPath length over the planner's, % (mean over runs, 95% CI over runs), on every " \
        "scenario both solved (the planner with a plan):\n\n" + "\n".join(gap_lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hppo_uav.experiments.planner_ceiling",
                                description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/planner")
    p.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    p.add_argument("--episodes", type=int, default=EPISODES)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--summarize", action="store_true", help="only print the tables of the finished presets")
    p.add_argument("--diagnose", action="store_true",
                   help="only print what the finished presets' scenarios without a plan have in common")
    p.add_argument("--pictures", type=int, default=0,
                   help="with --diagnose: draw this many of each preset's scenarios without a plan")
    args = p.parse_args(argv)
    out = Path(args.out)
    if args.summarize:
        print(summarize(out))
        return 0
    if args.diagnose:
        for preset in args.presets:
            if (out / f"ceiling_{preset}.json").exists():
                print(diagnose(out, preset, args.pictures), flush=True)
        return 0
    if args.episodes < 1 or args.workers < 1:
        print("error: --episodes and --workers must be >= 1", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    todo = [s for s in args.presets if not (out / f"ceiling_{s}.json").exists()]
    jobs = [(s, str(out), args.episodes) for s in todo]
    with mp.get_context("spawn").Pool(min(args.workers, max(1, len(jobs)))) as pool:
        for planner in pool.imap_unordered(_plan_preset, jobs):
            preset = planner["scenario"]
            c = {"scenario": preset, "episodes": planner["episodes"], "eval_s": planner["eval_s"],
                 **compare(planner, _all_records(preset)),
                 "planner_per_episode": {"status": planner["planner"]["status"],
                                         "method": planner["planner"]["method"],
                                         "fallback": planner["planner"]["fallback"],
                                         "event": planner["per_episode"]["event"],
                                         "length_m": planner["per_episode"]["length_m"],
                                         "expansions": planner["planner"]["expansions"]}}
            (out / f"ceiling_{preset}.json").write_text(json.dumps(c, indent=1) + "\n")
            (out / f"planner_{preset}.json").unlink(missing_ok=True)
            print(f"{preset}: solved {c['shares']['solved']['pct']:.1f} %, missed {len(c['missed'])}, "
                  f"{planner['eval_s']:.0f} s", flush=True)
    print(summarize(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
