"""Test episodes and their statistics: success rate, range, flight time, events, decision time."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.rollout import Controller, fly
from hppo_uav.stats import wilson_interval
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
    events: dict[str, int] = field(default_factory=dict)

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
            "events": self.events,
        }


TEST_SEED_BASE = 2**32
"""Test episodes are seeded from here up: training layout streams are seeded by 32-bit numbers
spawned from the run seed, so test scenarios are never ones a training run drew."""


def evaluate(env: ManeuverEnv, controller: Controller, episodes: int, seed: int = 0,
             progress=None) -> EvalResult:
    """Fly ``episodes`` episodes, episode j reset with seed + j; ``progress(j)`` after each."""
    events: Counter[str] = Counter({name: 0 for name in EVENT_NAMES[1:]})
    ranges, times, decision, per_episode, all_ranges = [], [], [], [], []
    for j in range(episodes):
        before = len(decision)
        flight = fly(env, controller, seed=seed + j, decision_times=decision)
        per_episode.append(sum(decision[before:]))
        all_ranges.append(flight.path_length_m)
        events[flight.event] += 1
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
        events=dict(events),
    )
