"""Test episodes and their statistics: success rate, range, flight time, events, decision time."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.rollout import Controller, fly
from hppo_uav.stats import wilson_interval
from hppo_uav.world.config import DisturbanceConfig
from hppo_uav.world.physics import EVENT_NAMES


@dataclass
class EvalResult:
    episodes: int
    success_rate: float
    success_ci95: tuple[float, float]
    """Wilson score interval of the success rate."""
    mean_range_m: float
    """Mean path length of the successful flights (the paper's "range")."""
    mean_flight_time_s: float
    """Mean flight time of the successful flights."""
    decision_us_per_step: float
    """Median wall time of one controller call, in microseconds."""
    decision_ms_per_episode: float = math.nan
    """Mean total controller time of one episode, in milliseconds."""
    mean_range_all_m: float = math.nan
    """Mean path length over all flights, arrived or not."""
    mean_return: float = math.nan
    """Mean undiscounted return of an episode under the env's reward."""
    events: dict[str, int] = field(default_factory=dict)
    per_episode: dict[str, list] = field(default_factory=dict)
    """Episode by episode (in test-seed order): "event", "length_m", "time_s"; what the optimality
    gap against a planner's run on the same seeds is computed from; and "return"."""

    def as_dict(self) -> dict:
        return {
            "episodes": self.episodes,
            "success_rate": self.success_rate,
            "success_ci95": list(self.success_ci95),
            "mean_range_m": self.mean_range_m,
            "mean_flight_time_s": self.mean_flight_time_s,
            "decision_us_per_step": self.decision_us_per_step,
            "decision_ms_per_episode": self.decision_ms_per_episode,
            "mean_range_all_m": self.mean_range_all_m,
            "mean_return": self.mean_return,
            "events": self.events,
            "per_episode": self.per_episode,
        }


TEST_SEED_BASE = 2**32
"""Test episodes are seeded from here up: training layout streams are seeded by 32-bit numbers
spawned from the run seed, so test scenarios are never ones a training run drew."""

VALIDATION_SEED_BASE = 2**33
"""Validation episodes (tuning sweeps) are seeded from here up: drawn like the training layouts
but disjoint from them (32-bit seeds) and from the test scenarios (2^32 up to 2^32 + 999,999),
so a sweep chooses settings without ever looking at the test set."""

SEED_BASES = {"test": TEST_SEED_BASE, "validation": VALIDATION_SEED_BASE}


def policy_env(policy, scenario: str | None) -> ManeuverEnv:
    """The single env a trained policy flies in: the scenario given (default: the one it was
    trained on) in the policy's own world settings; the arena must be the one it was trained in."""
    from hppo_uav.errors import UserError

    name = scenario or policy.scenario
    if name is None:
        raise UserError("the policy does not name its training scenario; pass --scenario")
    source = name
    if scenario is None:
        from pathlib import Path

        from hppo_uav.world.scenario import PRESETS, scenario_from_dict

        if name not in PRESETS and not Path(name).is_file():
            kept = policy.meta.get("scenario_map")
            if not isinstance(kept, dict):
                raise UserError(f"the policy was trained on scenario file {name}, not found from {Path.cwd()}; "
                                "pass --scenario")
            source = scenario_from_dict(kept, where=f"the policy's copy of {name}", default_name=Path(name).stem)
    # The test world is still: a policy trained under disturbances is tested without them unless
    # they are asked for (evaluate --disturb / --sweep), so its numbers compare with any other's.
    still = dataclasses.replace(policy.world, disturbances=DisturbanceConfig())
    env = ManeuverEnv(source, config=still)
    arena = env.scenario.arena
    trained = policy.meta.get("arena_m")
    if trained is not None and [arena.length_m, arena.width_m] != list(trained):
        raise UserError(f"--scenario {name}: arena {arena.length_m:g} x {arena.width_m:g} m differs from the "
                        f"policy's {trained[0]:g} x {trained[1]:g} m")
    return env


def evaluate(env: ManeuverEnv, controller: Controller, episodes: int, seed: int = 0,
             progress=None) -> EvalResult:
    """Fly ``episodes`` episodes, episode j reset with seed + j; ``progress(j)`` after each."""
    events: Counter[str] = Counter({name: 0 for name in EVENT_NAMES[1:]})
    ranges, times, decision, per_episode, all_ranges = [], [], [], [], []
    detail: dict[str, list] = {"event": [], "length_m": [], "time_s": [], "return": []}
    for j in range(episodes):
        before = len(decision)
        flight = fly(env, controller, seed=seed + j, decision_times=decision)
        per_episode.append(sum(decision[before:]))
        all_ranges.append(flight.path_length_m)
        events[flight.event] += 1
        detail["event"].append(flight.event)
        detail["length_m"].append(round(flight.path_length_m, 3))
        detail["time_s"].append(flight.flight_time_s)
        detail["return"].append(round(float(flight.rewards.sum()), 4))
        if flight.event == "arrival":
            ranges.append(flight.path_length_m)
            times.append(flight.flight_time_s)
        if progress is not None:
            progress(j + 1)
    wins = events["arrival"]
    return EvalResult(
        episodes=episodes,
        success_rate=wins / episodes if episodes else math.nan,
        success_ci95=wilson_interval(wins, episodes),
        mean_range_m=float(np.mean(ranges)) if ranges else math.nan,
        mean_flight_time_s=float(np.mean(times)) if times else math.nan,
        decision_us_per_step=float(np.median(decision) * 1e6) if decision else math.nan,
        decision_ms_per_episode=float(np.mean(per_episode) * 1e3) if per_episode else math.nan,
        mean_range_all_m=float(np.mean(all_ranges)) if all_ranges else math.nan,
        mean_return=float(np.mean(detail["return"])) if detail["return"] else math.nan,
        events=dict(events),
        per_episode=detail,
    )


def near_optimal_plans(record: dict) -> list[bool] | None:
    """Which episodes of a planner's evaluation record the optimality gap is measured on: for the
    hybrid A* planner's records (they carry "status"), every scenario it solved (not those it flew
    on the reactive fallback); for records of the earlier lattice planner, the episodes its first,
    near-optimal search (weight 1.2) planned rather than its greedy fallback, whose paths only
    proved solvability; None (all) for records that are not a planner's."""
    planner = record.get("planner")
    if not isinstance(planner, dict):
        return None
    if "status" in planner:
        return [s == "solved" for s in planner["status"]]
    if "first_search" in planner:
        return [bool(x) for x in planner["first_search"]]
    if "expansions" in planner:  # records written before "first_search": the fallback started at 30,000
        return [e < 30_000 for e in planner["expansions"]]
    return None


def success_over_planner_solved(episodes: dict[str, list], reference: dict) -> dict | None:
    """Success over the scenarios a planner's evaluation record (the hybrid A* planner's, on the
    same test seeds) solved, beside the success over all: the share of those episodes arrived in
    and its Wilson interval; None for a reference without per-scenario outcomes."""
    status = reference.get("planner", {}).get("status") if isinstance(reference.get("planner"), dict) else None
    if status is None:
        return None
    n = min(len(episodes["event"]), len(status))
    solved = [j for j in range(n) if status[j] == "solved"]
    wins = sum(episodes["event"][j] == "arrival" for j in solved)
    return {"episodes": len(solved), "success_rate": wins / len(solved) if solved else math.nan,
            "success_ci95": list(wilson_interval(wins, len(solved)))}


def optimality_gap(episodes: dict[str, list], reference: dict[str, list],
                   include: list[bool] | None = None) -> dict[str, float]:
    """Path length relative to a reference (the planner's) on the episodes both arrived in, given
    the ``per_episode`` records of two evaluations on the same test seeds (the shorter one sets the
    count); ``include`` restricts it further (e.g. to :func:`near_optimal_plans`). Returns the
    number of such episodes, the mean excess length in percent with its 95% Student-t interval over
    episodes, and the median ratio."""
    from hppo_uav.stats import mean_ci95

    n = min(len(episodes["event"]), len(reference["event"]))
    ratios = [episodes["length_m"][j] / reference["length_m"][j] for j in range(n)
              if episodes["event"][j] == "arrival" and reference["event"][j] == "arrival"
              and reference["length_m"][j] > 0 and (include is None or include[j])]
    if not ratios:
        return {"episodes_both_arrived": 0, "excess_length_pct": math.nan,
                "excess_length_pct_ci95": [math.nan, math.nan], "median_length_ratio": math.nan}
    m, lo, hi = mean_ci95([100.0 * (r - 1.0) for r in ratios])
    return {"episodes_both_arrived": len(ratios), "excess_length_pct": m, "excess_length_pct_ci95": [lo, hi],
            "median_length_ratio": float(np.median(ratios))}
