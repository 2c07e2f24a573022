"""Grids of runs against the learning targets: train each run, test it on the same 1,000
held-out scenarios, and tabulate mean and 95% CI over seeds.

    python -m hppo_uav.experiments.targets --budget paper --algos hppo ppo --seeds 0 1 2 --out runs/targets
    python -m hppo_uav.experiments.targets --summarize runs/targets        # the markdown table again

Resumable: each finished run leaves ``RUN/eval.json``; running the command again skips it, and a
run killed half-way resumes from its checkpoint. ``--shield hold|recover`` also tests each trained
run behind the safety shield (``RUN/eval-shield-CHECK.json``, a row of its own tagged
``TAG+shield-CHECK``); on a finished grid it only adds those tests. ``--set KEY=VALUE`` changes a
TrainConfig setting for every run of the grid (ablations), and ``--tag`` names the variant in the
folder names.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

from hppo_uav.controllers import BASELINES
from hppo_uav.errors import UserError
from hppo_uav.experiments.job import SPLITS, Job, run_dir
from hppo_uav.experiments.paper import PAPER_SUCCESS
from hppo_uav.files import write_atomic
from hppo_uav.learners.run_config import PAPER_BUDGETS
from hppo_uav.stats import mean_ci95

BUDGETS = {
    "smoke": {"paper-5": 20_480, "paper-10": 20_480, "paper-15": 20_480},
    "paper": dict(PAPER_BUDGETS),
    "long": {"paper-5": 10_000_000, "paper-10": 10_000_000, "paper-15": 10_000_000},
}
__all__ = ["BUDGETS", "EVAL_ALGOS", "PAPER_SUCCESS", "Job", "cell_stats", "fmt_ci", "main", "run_dir", "run_one",
           "summarize"]


def run_one(job: Job | dict[str, Any]) -> dict[str, Any]:
    """Train (or resume) one run, then test it on ``episodes`` held-out scenarios; returns the result.
    A job that crossed a process boundary arrives as ``Job.to_dict()``'s plain values. The run folder
    is held (hppo_uav.runlock) from start to end: a second process on it is refused."""
    from hppo_uav.runlock import hold

    if isinstance(job, dict):
        job = Job.from_dict(job)
    folder = Path(job.dir)
    done = folder / "eval.json"
    plain = json.loads(done.read_text()) if done.exists() else {}
    shielded = folder / f"eval-shield-{job.shield}.json"
    if "per_episode" in plain and (not job.shield or shielded.exists()):
        return json.loads(shielded.read_text()) if job.shield else plain
    with hold(folder, "run folder", what=f"run {folder.name} of a grid (parent pid {os.getppid()})"):
        if "per_episode" not in plain:
            plain = _train_and_test(job)
        return _test_behind_shield(job, plain, shielded) if job.shield else plain


def _test_behind_shield(job: Job, plain: dict[str, Any], done: Path) -> dict[str, Any]:
    """Test a trained run on the same scenarios as ``plain`` (its eval.json) behind the shield."""
    from hppo_uav.controllers.shield import Shield, ShieldConfig
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import SEED_BASES, evaluate
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.learners.train import git_commit
    from hppo_uav.threads import limit_threads

    limit_threads(job.threads)
    policy = TrainedPolicy.load(Path(job.dir))
    env = ManeuverEnv(job.scenario, config=policy.world)
    settings = ShieldConfig(recover=job.shield == "recover")
    shield = Shield(policy, env, settings)
    t0 = time.perf_counter()
    res = evaluate(env, shield, plain["episodes"], seed=SEED_BASES[plain["split"]])
    tag = f"{plain.get('tag', '')}+shield-{job.shield}"
    out = {**{k: plain[k] for k in ("algo", "scenario", "budget", "split", "seed", "steps", "train_s", "commit",
                                    "set")},
           "tag": tag, "eval_s": time.perf_counter() - t0, "shield_commit": git_commit(),
           "shield": {"check": job.shield, "horizon_steps": settings.horizon_steps, "margin_m": settings.margin_m,
                      "interventions": shield.interventions, "decisions": shield.decisions},
           **res.as_dict()}
    _write_record(done, out)
    return out


def _train_and_test(job: Job) -> dict[str, Any]:
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import SEED_BASES, evaluate
    from hppo_uav.learners.baselines import SB3_ALGOS, train_sb3
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.learners.run_config import train_config  # one builder of a run's settings for the CLI and the grid
    from hppo_uav.learners.train import Trainer
    from hppo_uav.threads import limit_threads

    limit_threads(job.threads)
    folder = Path(job.dir)
    done = folder / "eval.json"
    if job.algo in EVAL_ALGOS:
        return _evaluate_controller(job, done)
    cfg = train_config(job.algo, job.scenario, job.seed, job.steps,
                       [*job.sets, f"torch_threads={job.threads}"])
    t0 = time.perf_counter()
    if not (folder / "policy.json").exists():
        if cfg.algo in SB3_ALGOS:  # no resume: a killed SB3 run trains again
            train_sb3(cfg, folder)
        else:
            Trainer(cfg, folder, resume=(folder / "checkpoint.json").exists()).run()
    train_s = time.perf_counter() - t0
    if done.exists():  # a record from before per-episode data: test again (deterministic), keep its train time
        train_s = json.loads(done.read_text())["train_s"]
    policy = TrainedPolicy.load(folder)
    env = ManeuverEnv(job.scenario, config=policy.world)
    split = job.split
    res = evaluate(env, policy, job.episodes, seed=SEED_BASES[split])
    out = {"algo": job.algo, "tag": job.tag, "scenario": job.scenario, "budget": job.budget,
           "split": split,
           "seed": job.seed, "steps": cfg.total_steps if cfg.algo in SB3_ALGOS else cfg.iterations * cfg.batch_steps,
           "train_s": train_s, "commit": policy.meta.get("commit", "unknown"),  # the code that trained it
           "set": list(job.sets), **res.as_dict()}
    _write_record(done, out)
    return out


EVAL_ALGOS = BASELINES
"""Controllers that need no training: tested once per scenario (seed 0)."""


def _evaluate_controller(job: Job, done: Path) -> dict[str, Any]:
    from hppo_uav.controllers import baseline_controller
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import SEED_BASES, evaluate
    from hppo_uav.learners.train import git_commit

    env = ManeuverEnv(job.scenario)
    ctl = baseline_controller(job.algo, env)
    t0 = time.perf_counter()
    split = job.split
    res = evaluate(env, ctl, job.episodes, seed=SEED_BASES[split])
    out = {"algo": job.algo, "tag": job.tag, "scenario": job.scenario, "budget": job.budget,
           "split": split, "seed": 0, "steps": 0, "train_s": 0.0, "eval_s": time.perf_counter() - t0,
           "commit": git_commit(),
           "set": [], **res.as_dict()}
    if job.algo == "planner":
        out["planner"] = ctl.summary()
    _write_record(done, out)
    return out


def _write_record(done: Path, out: dict[str, Any]) -> None:
    """Write a run's eval.json atomically."""
    write_atomic(done, (json.dumps(out, indent=1) + "\n").encode())


def cell_stats(results: list[dict[str, Any]], planner: dict[str, Any] | None = None) -> dict[str, Any]:
    """The statistics of one method on one preset over its runs (eval.json records): success as the
    mean and 95% CI over seeds (a single run: the Wilson interval over its test episodes), range,
    flight time, decision times, events per 1000 episodes, training time, and the optimality gap
    against the planner's record of the same test episodes: per run, then the mean and CI over runs
    (a single run: the CI over its episodes). Records of ``evaluate --json`` (no steps, no training
    time) give steps None and training time 0."""
    from hppo_uav.evaluation import near_optimal_plans, optimality_gap
    from hppo_uav.stats import wilson_interval

    m, lo, hi = mean_ci95([100 * r["success_rate"] for r in results])
    ci_over = "seeds"
    if len(results) == 1:
        r = results[0]
        lo, hi = (100 * x for x in wilson_interval(r["events"]["arrival"], r["episodes"]))
        ci_over = "episodes"
    episodes = sum(r["episodes"] for r in results)
    c: dict[str, Any] = {
        "seeds": len(results), "steps": results[0].get("steps"), "test_episodes": results[0]["episodes"],
        "success_pct": m, "success_lo": lo, "success_hi": hi, "ci_over": ci_over,
        "range_m": mean_ci95([r["mean_range_m"] for r in results])[0],
        "flight_time_s": mean_ci95([r["mean_flight_time_s"] for r in results])[0],
        "decision_ms_per_episode": mean_ci95([r["decision_ms_per_episode"] for r in results])[0],
        "decision_us_per_step": mean_ci95([r["decision_us_per_step"] for r in results])[0],
        **{f"{k}_per_1000": sum(r["events"].get(k, 0) for r in results) * 1000 / episodes
           for k in ("collision", "out_of_bounds", "timeout")},
        "train_s": sum(r.get("train_s", 0.0) for r in results),
    }
    gap_m = gap_lo = gap_hi = math.nan
    if (planner is not None and results[0]["algo"] != "planner" and "per_episode" in planner
            and all("per_episode" in r for r in results)):
        include = near_optimal_plans(planner)
        gaps = [optimality_gap(r["per_episode"], planner["per_episode"], include) for r in results]
        if len(gaps) == 1:
            gap_m, (gap_lo, gap_hi) = gaps[0]["excess_length_pct"], gaps[0]["excess_length_pct_ci95"]
        else:
            gap_m, gap_lo, gap_hi = mean_ci95([g["excess_length_pct"] for g in gaps])
    c.update(gap_pct=gap_m, gap_lo=gap_lo, gap_hi=gap_hi)
    return c


def fmt_ci(m: float, lo: float, hi: float, digits: int = 1) -> str:
    """"m (lo-hi)", "m" without an interval, "" without a value."""
    if m != m:
        return ""
    return f"{m:.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f})" if lo == lo else f"{m:.{digits}f}"


def summarize(results: list[dict[str, Any]]) -> str:
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["budget"], r["scenario"], r["algo"], r.get("tag", "")), []).append(r)
    lines = ["| budget | scenario | algorithm | seeds | steps | success % (mean, 95% CI over seeds; * one run: over "
             "its episodes) | paper % | "
             "range m | flight time s | collision / out of bounds / timeout per 1000 | decision µs/step | "
             "path over the planner's % (both arrived) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    planners = {r["scenario"]: r for r in results if r["algo"] == "planner" and "per_episode" in r}
    order = {name: j for j, name in enumerate(("paper-5", "paper-10", "paper-15"))}

    def key(item):
        budget, scenario, algo, tag = item[0]
        return (list(BUDGETS).index(budget) if budget in BUDGETS else 9, order.get(scenario, 9), scenario, tag, algo)

    for (budget, scenario, algo, tag), rs in sorted(groups.items(), key=key):
        c = cell_stats(rs, planners.get(scenario))
        paper = PAPER_SUCCESS.get(algo, {}).get(scenario)
        name = algo + (f" ({tag})" if tag else "")
        decision = (f"{c['decision_ms_per_episode']:.0f} ms per scenario" if algo == "planner"  # its steps replay
                    else f"{c['decision_us_per_step']:.0f}")
        lines.append(f"| {budget} | {scenario} | {name} | {len(rs)} | {rs[0]['steps']:,} | "
                     f"{fmt_ci(c['success_pct'], c['success_lo'], c['success_hi'])}{'*' * (len(rs) == 1)} | "
                     f"{'' if paper is None else f'{100 * paper:.0f}'} | "
                     f"{c['range_m']:.0f} | {c['flight_time_s']:.0f} | "
                     f"{c['collision_per_1000']:.0f} / {c['out_of_bounds_per_1000']:.0f} / "
                     f"{c['timeout_per_1000']:.0f} | {decision} | {fmt_ci(c['gap_pct'], c['gap_lo'], c['gap_hi'])} |")
    return "\n".join(lines)


def collect(out: Path) -> list[dict[str, Any]]:
    """Every record under ``out``: each run's eval.json, and its tests behind the shield."""
    return [json.loads(p.read_text()) for p in sorted([*out.glob("*/eval.json"), *out.glob("*/eval-shield-*.json")])]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hppo_uav.experiments.targets", description=__doc__.splitlines()[0])
    p.add_argument("--budget", choices=list(BUDGETS), default="paper")
    p.add_argument("--algos", nargs="+", default=["hppo", "ppo"])
    p.add_argument("--scenarios", nargs="+", default=["paper-5", "paper-10", "paper-15"])
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="seeds to train (default 0 1 2); with --summarize: only these seeds' runs (default all)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--split", choices=list(SPLITS), default="test",
                   help="test on the held-out test scenarios (default) or on validation scenarios drawn "
                        "like the training layouts (tuning sweeps: never look at the test set)")
    p.add_argument("--workers", type=int, default=2, help="runs at once (default 2, one torch thread each)")
    p.add_argument("--threads", type=int, default=0,
                   help="torch and numba threads per run (default: 1 with several workers, else 2); 1 when "
                        "another job shares a 2-core machine")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--tag", default="", help="variant name in folder names and tables")
    p.add_argument("--variant", action="append", default=[], metavar="TAG:KEY=VALUE[,KEY=VALUE...]",
                   help="one more variant of the grid, on top of --set (repeatable; an ablation table)")
    p.add_argument("--out", default="runs/targets")
    p.add_argument("--summarize", nargs="+", default=None, metavar="DIR",
                   help="only print the table of the runs in these folders")
    p.add_argument("--tags", nargs="+", default=None, help="with --summarize: only these variants ('' = untagged)")
    p.add_argument("--shield", choices=("hold", "recover"), default="",
                   help="also test each trained run behind the safety shield with this check (a row tagged "
                        "TAG+shield-CHECK)")
    args = p.parse_args(argv)
    try:
        if args.summarize:
            rows = [r for d in args.summarize for r in collect(Path(d))]
            if args.tags is not None:
                rows = [r for r in rows if r.get("tag", "") in args.tags]
            if args.seeds is not None:
                rows = [r for r in rows if r.get("seed") in args.seeds]
            print(summarize(rows))
            return 0
        if args.threads < 0:
            raise UserError(f"--threads {args.threads}: expected 1 or more (0 = the default)")
        if args.workers < 1:
            raise UserError(f"--workers {args.workers}: expected 1 or more")
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        threads = args.threads or (1 if args.workers > 1 else 2)
        variants = [(args.tag, list(args.set))]
        for spec in args.variant:
            tag, sep, sets = spec.partition(":")
            if not sep or not tag:
                raise UserError(f"--variant {spec!r}: expected TAG:KEY=VALUE[,KEY=VALUE...]")
            variants.append((tag, list(args.set) + [x for x in sets.split(",") if x]))
        jobs = [Job(a, s, seed, args.budget, BUDGETS[args.budget][s], args.episodes,
                    str(run_dir(out, a, s, args.budget, seed, tag)), tuple(sets), tag, threads, split=args.split,
                    shield=args.shield)
                for tag, sets in variants for s in args.scenarios for a in args.algos if a not in EVAL_ALGOS
                for seed in args.seeds or (0, 1, 2)]
        # Controllers without training: once per scenario, first (the planner is the slowest job).
        jobs[:0] = [Job(a, s, 0, args.budget, 0, args.episodes, str(out / f"{a}-{s}"), threads=threads,
                        split=args.split)
                    for a in args.algos if a in EVAL_ALGOS for s in args.scenarios]
        t0 = time.perf_counter()
        results = []
        with mp.get_context("spawn").Pool(args.workers) as pool:
            for j, r in enumerate(pool.imap_unordered(run_one, [job.to_dict() for job in jobs]), 1):
                results.append(r)
                print(f"[{j}/{len(jobs)}, {time.perf_counter() - t0:.0f} s] {r['algo']} {r['scenario']} seed "
                      f"{r['seed']}{' behind the shield' if 'shield' in r else ''}: success "
                      f"{100 * r['success_rate']:.1f} %", flush=True)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"\n{platform.node()} ({mp.cpu_count()} cores), {len(results)} runs\n")
    print(summarize(collect(out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
