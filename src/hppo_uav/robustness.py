"""Robustness sweeps: one controller on the same test scenarios at each level of a disturbance.

``hppo-uav evaluate RUN --sweep wind_mps=0,2,4,6`` calls :func:`sweep`; each level's world is the
controller's own with that one disturbance set (plus any fixed ones), and every level flies the same
test seeds, hence the same layouts (the disturbance draws have streams of their own).
"""

from __future__ import annotations

import dataclasses
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.errors import UserError
from hppo_uav.evaluation import EvalResult, evaluate
from hppo_uav.world.config import DISTURBANCES, DisturbanceConfig, WorldConfig


@dataclass(frozen=True)
class SweepLevel:
    """One level of a sweep and the controller's results there."""

    level: float
    result: EvalResult


def parse_levels(text: str) -> tuple[str, list[float]]:
    """``NAME=V1,V2,...`` -> (name, levels), naming a bad part."""
    name, sep, values = text.partition("=")
    if not sep or name not in DISTURBANCES:
        raise UserError(f"--sweep {text!r}: expected NAME=V1,V2,... with NAME one of {', '.join(DISTURBANCES)}")
    try:
        levels = [float(v) for v in values.split(",") if v.strip()]
    except ValueError:
        raise UserError(f"--sweep {text!r}: levels must be numbers") from None
    if not levels:
        raise UserError(f"--sweep {text!r}: give at least one level")
    return name, levels


def with_disturbances(world: WorldConfig, values: dict[str, float]) -> WorldConfig:
    """``world`` with these disturbance settings (the others as they are), validated."""
    current = dataclasses.asdict(world.disturbances)
    for key, value in values.items():
        current[key] = int(value) if key == "action_delay_steps" and float(value).is_integer() else value
    return dataclasses.replace(world, disturbances=DisturbanceConfig.from_dict(current))


def sweep(make_env: Callable[[WorldConfig], ManeuverEnv], base: WorldConfig,
          make_controller: Callable[[ManeuverEnv], Callable], name: str, levels: list[float],
          episodes: int, seed: int, progress: Callable[[int, int], None] | None = None) -> list[SweepLevel]:
    """Evaluate at each level: ``make_env(world)`` builds that level's env, ``make_controller(env)``
    the controller flying it (a planner plans in its own env); episodes reset with seed + j."""
    out = []
    for n, level in enumerate(levels):
        env = make_env(with_disturbances(base, {name: level}))
        done = (lambda j, n=n: progress(n, j)) if progress is not None else None
        out.append(SweepLevel(level, evaluate(env, make_controller(env), episodes, seed=seed, progress=done)))
    return out


def sweep_rows(levels: list[SweepLevel]) -> list[dict]:
    """The sweep as plain rows (for JSON and the table)."""
    rows = []
    for s in levels:
        r = s.result
        rows.append({"level": s.level, "success_rate": r.success_rate, "success_ci95": list(r.success_ci95),
                     "mean_range_m": r.mean_range_m, "events": r.events})
    return rows


def sweep_png(levels: list[SweepLevel], name: str, title: str, path: Path) -> Path:
    """Success rate (with its 95 % interval) against the level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [s.level for s in levels]
    y = [100 * s.result.success_rate for s in levels]
    lo = [100 * (s.result.success_rate - s.result.success_ci95[0]) for s in levels]
    hi = [100 * (s.result.success_ci95[1] - s.result.success_rate) for s in levels]
    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=120)
    ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3)
    ax.set_xlabel(name)
    ax.set_ylabel("success rate (%), 95 % CI")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.set_title(textwrap.fill(title, 70), fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
