"""``hppo-uav evaluate``: test a policy, the planner or the reactive controller; a robustness sweep."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from contextlib import contextmanager
from pathlib import Path

from hppo_uav.cli.common import (
    evaluate_with_bar,
    positive,
    print_result,
    shield_settings,
    writable_dir,
)
from hppo_uav.errors import UserError
from hppo_uav.learners import policy_path


def run(args: argparse.Namespace) -> int:
    from hppo_uav.evaluation import SEED_BASES, policy_env
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.rollout import fly

    episodes = positive(args.episodes, "--episodes")
    for flag, value, ext in (("--png", args.png, ".png"), ("--gif", args.gif, ".gif")):
        if value is not None and Path(value).suffix.lower() != ext:
            raise UserError(f"{flag} {value}: must end in {ext}")
    if args.replay is not None and Path(args.replay).exists() and not Path(args.replay).is_dir():
        raise UserError(f"--replay {args.replay}: exists and is not a folder")
    if (args.policy is None) == (args.algo is None):
        raise UserError("give either a policy (run folder or file) or --algo planner|reactive, not both or neither")
    if args.split != "test" and (args.reference or args.replay or args.sweep):
        raise UserError("--reference, --replay and --sweep use the test scenarios; drop --split validation")
    base = SEED_BASES[args.split]
    reference = _load_reference(args.reference, args.seed, episodes) if args.reference else None
    _refuse_busy_run_folders(("--png", args.png), ("--gif", args.gif))
    fixed = _disturb_values(args.disturb)
    shield = shield_settings(args)
    if args.sweep is not None:
        if shield is not None:
            raise UserError("--shield works with a plain evaluation, not with --sweep")
        return _sweep(args, episodes, fixed)
    trained: dict = {}
    if args.algo is not None:
        from hppo_uav.controllers import baseline_controller
        from hppo_uav.envs.single import ManeuverEnv

        env = ManeuverEnv(args.scenario or "paper-5")
        if fixed:
            env = _with_disturbances(env, fixed)
        env = _with_reward(env, args.reward)
        ctl = baseline_controller(args.algo, env)
        algo, title = args.algo, ("planner (full knowledge)" if args.algo == "planner"
                                  else "reactive controller (potential field)")
    else:
        ctl = TrainedPolicy.load(policy_path(args.policy))
        env = policy_env(ctl, args.scenario)
        if fixed:
            env = _with_disturbances(env, fixed)
        env = _with_reward(env, args.reward)
        algo, title = ctl.algo, ctl.describe()
        trained = {"trained_commit": ctl.meta.get("commit", "unknown")}  # the code that trained the policy
    if shield is not None:
        from hppo_uav.controllers.shield import Shield

        ctl = Shield(ctl, env, shield)
        title += ", behind the safety shield"
    if reference is not None and reference["scenario"] != env.scenario.name:
        raise UserError(f"--reference {args.reference}: made on scenario {reference['scenario']!r}, this "
                        f"evaluation runs on {env.scenario.name!r}: the episodes would not match")
    result = evaluate_with_bar(env, ctl, episodes, base + args.seed)
    from hppo_uav.learners.train import git_commit

    # commit: the code that flew it
    extra: dict = {"reward_mode": env.config.reward.mode, "commit": git_commit(), **trained}
    if args.algo == "planner":
        extra["planner"] = ctl.summary()
    if shield is not None:
        extra["shield"] = {"horizon_steps": shield.horizon_steps, "margin_m": shield.margin_m,
                           "check": "recover" if shield.recover else "hold",
                           "interventions": ctl.interventions, "decisions": ctl.decisions}
    if reference is not None:
        from hppo_uav.evaluation import near_optimal_plans, optimality_gap, success_over_planner_solved

        extra["optimality_gap"] = optimality_gap(result.per_episode, reference["per_episode"],
                                                 near_optimal_plans(reference))
        over_solved = success_over_planner_solved(result.per_episode, reference)
        if over_solved is not None:
            extra["success_over_planner_solved"] = over_solved
    written = []
    if args.png or args.gif:
        from hppo_uav.viz.render import save_gif, save_png

        flight = fly(env, ctl, seed=base + args.seed)
        with _holding_run_folders(("--png", args.png), ("--gif", args.gif)):
            if args.png:
                writable_dir(Path(args.png).parent, "--png")
                written.append(str(save_png(flight, Path(args.png))))
            if args.gif:
                writable_dir(Path(args.gif).parent, "--gif")
                written.append(str(save_gif(flight, Path(args.gif))))
    if args.replay is not None:
        from hppo_uav.learners import ALGO_NAMES
        from hppo_uav.replays import failure_pages

        pages = failure_pages(env, ctl, ALGO_NAMES.get(algo, algo), result.per_episode["event"], args.seed,
                              writable_dir(Path(args.replay), "--replay"))
        written += [str(p) for p in pages]
        if not pages:
            print(f"--replay: no page written, no test episode of {episodes} failed", file=sys.stderr)
    if args.json:
        print(json.dumps({"policy": None if args.policy is None else str(args.policy), "algo": algo,
                          "scenario": env.scenario.name, "split": args.split,
                          f"{args.split}_seeds": [args.seed, args.seed + episodes - 1],
                          **result.as_dict(), **extra}, indent=2))
        return 0
    print_result(f"{title}: {episodes} {args.split} episodes on {env.scenario.name} "
                  f"({args.split} seeds {args.seed}..{args.seed + episodes - 1})", result, extra)
    if written:
        print("wrote " + ", ".join(written))
    return 0


def _load_reference(path: str, seed: int, episodes: int) -> dict:
    """A planner's ``evaluate --json`` on the same test seeds, with at least as many episodes (its
    per-episode records, and for the hybrid A* planner each scenario's outcome)."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UserError(f"--reference {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UserError(f"--reference {path}: not valid JSON (expected the output of evaluate --json)") from None
    per = data.get("per_episode") if isinstance(data, dict) else None
    if not isinstance(per, dict) or not {"event", "length_m"} <= set(per):
        raise UserError(f"--reference {path}: holds no per-episode records (expected the output of evaluate --json)")
    seeds = data.get("test_seeds")
    first = seeds[0] if isinstance(seeds, list) and seeds else None
    if first != seed:
        raise UserError(f"--reference {path}: starts at test seed {first}, this evaluation at {seed}: the "
                        "episodes would not match")
    if data.get("algo") != "planner":
        raise UserError(f"--reference {path}: is an evaluation of {data.get('algo')!r}, not of the planner "
                        "(make it with evaluate --algo planner --json)")
    events, lengths = per["event"], per["length_m"]
    if not (isinstance(events, list) and isinstance(lengths, list) and len(events) == len(lengths)
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in lengths)):
        raise UserError(f"--reference {path}: its per-episode records are malformed")
    if len(events) < episodes:
        raise UserError(f"--reference {path}: holds {len(events)} episodes, this evaluation runs {episodes}: "
                        f"give --episodes {len(events)} or fewer, or a longer reference")
    if not isinstance(data.get("scenario"), str):
        raise UserError(f"--reference {path}: does not name its scenario")
    from hppo_uav.evaluation import near_optimal_plans

    try:
        include = near_optimal_plans(data)
    except (TypeError, ValueError, AttributeError):
        raise UserError(f"--reference {path}: its planner records are malformed") from None
    if include is not None and len(include) < episodes:
        raise UserError(f"--reference {path}: its planner records cover {len(include)} episodes, not {episodes}")
    return data


RUN_FOLDER_FILES = ("config.json", "checkpoint.json", "policy.json")
"""A folder holding one of these is a run folder: one writer at a time (hppo_uav.runlock)."""


def _run_folders(*outputs: tuple[str, str | None]) -> dict[Path, str]:
    """The run folders that outputs (flag, path or None) would be written into, with their flag."""
    found: dict[Path, str] = {}
    for flag, path in outputs:
        if path is not None:
            folder = Path(path).parent
            if any((folder / name).is_file() for name in RUN_FOLDER_FILES):
                found.setdefault(folder.resolve(), flag)
    return found


def _refuse_busy_run_folders(*outputs: tuple[str, str | None]) -> None:
    """Refuse at once, before the work, to write into a run folder another process holds."""
    from hppo_uav.runlock import holder_of

    for folder, flag in _run_folders(*outputs).items():
        holder = holder_of(folder)
        if holder is not None:
            raise UserError(f"{flag}: {folder} is in use by another hppo-uav process ({holder}); wait for it "
                            "to finish or write elsewhere")


@contextmanager
def _holding_run_folders(*outputs: tuple[str, str | None]):
    """Hold the lock of every run folder the outputs go into while they are written."""
    from contextlib import ExitStack

    from hppo_uav.runlock import hold

    with ExitStack() as stack:
        for folder, flag in _run_folders(*outputs).items():
            stack.enter_context(hold(folder, flag))
        yield


def _with_reward(env, mode: str | None):
    """The same env scored with reward ``mode`` (None: unchanged)."""
    if mode is None or mode == env.config.reward.mode:
        return env
    from hppo_uav.envs.single import ManeuverEnv

    config = dataclasses.replace(env.config, reward=dataclasses.replace(env.config.reward, mode=mode))
    return ManeuverEnv(env.scenario, config=config)


def _disturb_values(items: list[str]) -> dict[str, float]:
    from hppo_uav.world.config import DISTURBANCES

    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in DISTURBANCES:
            raise UserError(f"--disturb {item!r}: expected NAME=VALUE with NAME one of {', '.join(DISTURBANCES)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise UserError(f"--disturb {item!r}: the value must be a number") from None
    return out


def _with_disturbances(env, values: dict[str, float]):
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.robustness import with_disturbances

    return ManeuverEnv(env.scenario, config=with_disturbances(env.config, values))


def _sweep(args: argparse.Namespace, episodes: int, fixed: dict[str, float]) -> int:
    """``evaluate --sweep NAME=V1,V2,...``: a table with 95 % CIs and a PNG of success against the level."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn
    from rich.table import Table

    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE, policy_env
    from hppo_uav.robustness import parse_levels, sweep, sweep_png, sweep_rows, with_disturbances

    name, levels = parse_levels(args.sweep)
    if name in fixed:
        raise UserError(f"--disturb {name}: is the swept disturbance")
    png = Path(args.sweep_png or f"sweep-{name}.png")
    if png.suffix.lower() != ".png":
        raise UserError(f"--sweep-png {png}: must end in .png")
    if args.png or args.gif or args.replay or args.reference:
        raise UserError("--sweep does not combine with --png, --gif, --replay or --reference")
    if args.algo is not None:
        from hppo_uav.controllers import baseline_controller

        base_env = ManeuverEnv(args.scenario or "paper-5")
        algo, title = args.algo, args.algo

        def controller(env):
            return baseline_controller(args.algo, env)
    else:
        from hppo_uav.learners.policy import TrainedPolicy

        policy = TrainedPolicy.load(policy_path(args.policy))
        base_env = policy_env(policy, args.scenario)
        algo, title = policy.algo, policy.describe()

        def controller(env):
            return policy
    base = with_disturbances(base_env.config, fixed)
    for level in levels:  # every level checked before any episode flies
        with_disturbances(base, {name: level})
    scenario = base_env.scenario
    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(f"{name} sweep on {scenario.name}", total=episodes * len(levels))
        results = sweep(lambda world: ManeuverEnv(scenario, config=world), base, controller, name, levels,
                        episodes, TEST_SEED_BASE + args.seed,
                        progress=lambda n, j: bar.update(task, completed=n * episodes + j))
    writable_dir(png.parent, "--sweep-png")
    fixed_text = ", ".join(f"{k}={v:g}" for k, v in fixed.items())
    caption = (f"{title}: {episodes} test episodes per level on {scenario.name}"
               + (f", with {fixed_text}" if fixed_text else ""))
    sweep_png(results, name, caption, png)
    rows = sweep_rows(results)
    if args.json:
        print(json.dumps({"policy": None if args.policy is None else str(args.policy), "algo": algo,
                          "scenario": scenario.name, "test_seeds": [args.seed, args.seed + episodes - 1],
                          "sweep": name, "fixed_disturbances": fixed, "levels": rows, "png": str(png)}, indent=2))
        return 0
    table = Table(title=caption)
    for col in (name, "success rate (95% CI)", "mean range (m)", "collision", "out of bounds", "timeout"):
        table.add_column(col, justify="right")
    for r in rows:
        lo, hi = r["success_ci95"]
        ev = r["events"]
        table.add_row(f"{r['level']:g}", f"{100 * r['success_rate']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})",
                      f"{r['mean_range_m']:.0f}", str(ev.get("collision", 0)), str(ev.get("out_of_bounds", 0)),
                      str(ev.get("timeout", 0)))
    Console().print(table)
    print(f"wrote {png}")
    return 0
