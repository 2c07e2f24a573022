"""What several commands share: argument checks, the shield's settings from its flags, the scripted
controllers, the result table and the progress bar of test episodes."""

from __future__ import annotations

import argparse
from pathlib import Path

from hppo_uav.errors import UserError


def scripted_controller(name: str, config):
    """The scripted controller `--controller NAME` names: straight (no turning) or greedy (avoidance)."""
    import numpy as np

    if name == "straight":
        return lambda obs: np.zeros((len(obs), 2))
    from hppo_uav.controllers.greedy import GreedyAvoidController

    return GreedyAvoidController(config)


def positive(value: int, flag: str) -> int:
    if value < 1:
        raise UserError(f"{flag} must be >= 1, got {value}")
    return value


def writable_dir(path: Path, flag: str) -> Path:
    if path.exists() and not path.is_dir():
        raise UserError(f"{flag} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{flag} {path}: cannot create folder ({exc.strerror})") from None
    return path


def shield_settings(args: argparse.Namespace):
    """The shield's settings from --shield (and --shield-steps, --shield-margin), or None."""
    if not args.shield:
        if args.shield_steps is not None or args.shield_margin is not None or args.shield_check is not None:
            raise UserError("--shield-steps, --shield-margin and --shield-check need --shield")
        return None
    from hppo_uav.controllers.shield import ShieldConfig

    kw = {}
    if args.shield_steps is not None:
        kw["horizon_steps"] = positive(args.shield_steps, "--shield-steps")
    if args.shield_margin is not None:
        if not args.shield_margin >= 0:
            raise UserError(f"--shield-margin must be >= 0, got {args.shield_margin}")
        kw["margin_m"] = args.shield_margin
    if args.shield_check is not None:
        kw["recover"] = args.shield_check == "recover"
    return ShieldConfig(**kw)


def print_result(title: str, result, extra: dict | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    lo, hi = result.success_ci95
    table.add_row("success rate", f"{100 * result.success_rate:.1f} % (95% CI {100 * lo:.1f}-{100 * hi:.1f})")
    table.add_row("mean range of successful flights", f"{result.mean_range_m:.0f} m")
    table.add_row("mean flight time of successful flights", f"{result.mean_flight_time_s:.0f} s")
    table.add_row(f"mean return ({(extra or {}).get('reward_mode', 'paper')} reward)", f"{result.mean_return:.1f}")
    table.add_row("decision time per step (median)", f"{result.decision_us_per_step:.1f} µs")
    table.add_row("decision time per episode (mean)", f"{result.decision_ms_per_episode:.2f} ms")
    for name, count in result.events.items():
        table.add_row(f"episodes ending in {name}", str(count))
    extra = extra or {}
    if "planner" in extra:
        p = extra["planner"]
        table.add_row("plans: solved / unsolvable (proved) / not found",
                      " / ".join(str(p["outcomes"][o]) for o in ("solved", "unsolvable", "not found")))
        table.add_row("planning time per scenario (median / max)",
                      f"{p['compute_ms_median']:.0f} / {p['compute_ms_max']:.0f} ms")
    if "success_over_planner_solved" in extra:
        o = extra["success_over_planner_solved"]
        lo, hi = o["success_ci95"]
        table.add_row("success rate over the planner-solved scenarios",
                      f"{100 * o['success_rate']:.1f} % (95% CI {100 * lo:.1f}-{100 * hi:.1f}), n = {o['episodes']}")
    if "shield" in extra:
        sh = extra["shield"]
        table.add_row("shield interventions / decisions", f"{sh['interventions']} / {sh['decisions']}")
    if "optimality_gap" in extra:
        g = extra["optimality_gap"]
        lo, hi = g["excess_length_pct_ci95"]
        n = g["episodes_both_arrived"]
        table.add_row("path length over the planner's (both arrived)",
                      f"{g['excess_length_pct']:+.1f} % (95% CI {lo:.1f}-{hi:.1f}), n = {n}" if n
                      else "no episode where both arrived")
    Console().print(table)


def evaluate_with_bar(env, ctl, episodes: int, seed: int):
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from hppo_uav.evaluation import evaluate

    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(f"test episodes on {env.scenario.name}", total=episodes)
        return evaluate(env, ctl, episodes, seed=seed, progress=lambda j: bar.update(task, completed=j))
