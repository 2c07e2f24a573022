"""The reproduction's grid: the budgets (steps, seeds, test episodes, sweep values), the jobs of its
three experiments ("tables": Tables 3-5 and Figs. 9-12, every method on the three presets;
"lr_sweep": Fig. 8; "speed_sweep": Fig. 15), which are finished, and a rough cost model for the
ETA and --dry-run."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from hppo_uav.errors import UserError
from hppo_uav.experiments.job import Job, run_dir
from hppo_uav.experiments.targets import (
    BUDGETS,
    EVAL_ALGOS,
)

SCENARIOS = ("paper-5", "paper-10", "paper-15")
TABLE_ALGOS = ("hppo", "ppo", "sac", "ddpg")
ON_POLICY = ("hppo", "ppo")
NAMES = {"hppo": "H-PPO", "ppo": "PPO", "sac": "SAC", "ddpg": "DDPG", "planner": "planner (full knowledge)",
         "reactive": "reactive (potential field)"}
TABLE_NUMBER = {"paper-5": 3, "paper-10": 4, "paper-15": 5}
CURVE_FIGURE = {"paper-5": 9, "paper-10": 10, "paper-15": 11}
THREATS = {"paper-5": 5, "paper-10": 10, "paper-15": 15}
LEARNING_RATES = (0.1, 0.01, 0.001, 0.0001)
"""Fig. 8: H-PPO's learning rate (both levels), on paper-5."""
MAX_SPEEDS_MPS = (10.0, 15.0, 20.0, 25.0)
"""Fig. 15: the UAV's maximum speed, H-PPO on paper-5 (15 m/s is the world's default: the tables' run)."""
DEFAULT_MAX_SPEED_MPS = 15.0
SWEEP_SCENARIO = "paper-5"
TEST_EPISODES = 1000



@dataclass(frozen=True)
class Budget:
    """One budget of the reproduction: steps per preset, seeds, test episodes, sweep values."""

    name: str
    steps: dict[str, int]
    """Training env steps per preset."""
    on_policy_seeds: tuple[int, ...]
    """Seeds of H-PPO and PPO in the tables."""
    off_policy_seeds: tuple[int, ...]
    """Seeds of SAC and DDPG in the tables."""
    sweep_seeds: tuple[int, ...]
    """Seeds of each value of the learning-rate and speed sweeps (H-PPO on paper-5)."""
    episodes: int
    """Test episodes of every run, the same test seeds for every method."""
    learning_rates: tuple[float, ...] = LEARNING_RATES
    max_speeds_mps: tuple[float, ...] = MAX_SPEEDS_MPS
    sets: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Extra settings per algorithm (smoke: small batches, so that the curves have points)."""
    robustness_episodes: int = 100
    """Test episodes of each level of the report's robustness section (the first of the tables' test seeds)."""


_SMOKE_ON = ("num_envs=8", "num_steps=64")
_SMOKE_OFF = ("learning_starts=256", "log_every_steps=256", "buffer_size=10000")
GRID_BUDGETS = {
    "smoke": Budget("smoke", dict.fromkeys(SCENARIOS, 2048), (0,), (0,), (0,), episodes=10,
                    learning_rates=(0.01, 0.001), max_speeds_mps=(15.0, 25.0), robustness_episodes=2,
                    sets={"hppo": _SMOKE_ON, "ppo": _SMOKE_ON, "sac": _SMOKE_OFF, "ddpg": _SMOKE_OFF}),
    "paper": Budget("paper", dict(BUDGETS["paper"]), (0, 1, 2, 3, 4), (0, 1, 2), (0, 1, 2), TEST_EPISODES),
    "long": Budget("long", dict(BUDGETS["long"]), (0, 1, 2, 3, 4), (0, 1, 2), (0, 1, 2), TEST_EPISODES),
}
"""smoke: the pipeline in about a minute (numbers mean nothing); paper: the paper's budgets
(300k / 480k / 720k steps); long: 10M steps per run."""


def make_job(algo: str, scenario: str, seed: int, budget: str, steps: int, episodes: int, runs: Path,
             sets: list[str] | tuple[str, ...] = (), tag: str = "", experiment: str = "tables",
             value: float | None = None) -> Job:
    """One job for ``run_one``. The folder name depends only on what the run is (algorithm, tag,
    preset, budget, seed; for the controllers the test episodes), so a rerun finds it again."""
    if algo in EVAL_ALGOS:
        folder = runs / (f"{algo}-{scenario}" + ("" if episodes == TEST_EPISODES else f"-e{episodes}"))
        seed, steps, sets, tag = 0, 0, (), ""
    else:
        folder = run_dir(runs, algo, scenario, budget, seed, tag)
    return Job(algo, scenario, seed, budget, steps, episodes, str(folder), tuple(sets), tag, 1, experiment,
               None if value is None else float(value))


def grid(budget: str, out: str | Path) -> list[Job]:
    """Every job of the reproduction at this budget, runs under ``OUT/runs``. A run that serves two
    experiments (H-PPO on paper-5 at 15 m/s is also the tables' run) appears once per experiment
    with the same folder; :func:`run_jobs` runs it once."""
    if budget not in GRID_BUDGETS:
        raise UserError(f"--budget {budget!r}: must be one of {', '.join(GRID_BUDGETS)}")
    b = GRID_BUDGETS[budget]
    runs = Path(out) / "runs"
    jobs = [make_job(a, s, 0, budget, 0, b.episodes, runs) for a in EVAL_ALGOS for s in SCENARIOS]
    for s in SCENARIOS:
        for a in TABLE_ALGOS:
            for seed in (b.on_policy_seeds if a in ON_POLICY else b.off_policy_seeds):
                jobs.append(make_job(a, s, seed, budget, b.steps[s], b.episodes, runs, b.sets.get(a, ())))
    base = b.sets.get("hppo", ())
    steps = b.steps[SWEEP_SCENARIO]
    for lr in b.learning_rates:
        sets = (*base, f"low.learning_rate={lr:g}", f"high.learning_rate={lr:g}")
        for seed in b.sweep_seeds:
            jobs.append(make_job("hppo", SWEEP_SCENARIO, seed, budget, steps, b.episodes, runs, sets,
                                 f"lr{lr:g}", "lr_sweep", lr))
    for v in b.max_speeds_mps:
        default = v == DEFAULT_MAX_SPEED_MPS
        sets = base if default else (*base, f"world.max_speed_mps={v:g}")
        for seed in b.sweep_seeds:
            jobs.append(make_job("hppo", SWEEP_SCENARIO, seed, budget, steps, b.episodes, runs, sets,
                                 "" if default else f"vmax{v:g}", "speed_sweep", v))
    return jobs


def unique_runs(jobs: list[Job]) -> list[Job]:
    """One job per run folder (the first one met)."""
    seen: dict[str, Job] = {}
    for job in jobs:
        seen.setdefault(job.dir, job)
    return list(seen.values())


# Rough cost of a run on one core (s), for the ETA and --dry-run: training steps per second and
# test time per episode, from the runs of scripts/hppo_ppo_results.sh and scripts/baselines_results.sh
# on a 2-core machine.
STEPS_PER_S = {"hppo": 6300.0, "ppo": 7000.0, "sac": 1200.0, "ddpg": 1800.0, "sb3-ppo": 3000.0}
TEST_S_PER_EPISODE = {"planner": 1.0, "reactive": 0.02}
START_S = 6.0


def estimate_s(job: Job) -> float:
    """Seconds one run takes on one core (a rough model; see STEPS_PER_S)."""
    test = job.episodes * TEST_S_PER_EPISODE.get(job.algo, 0.03)
    return START_S + job.steps / STEPS_PER_S.get(job.algo, 3000.0) + test



def finished(job: Job) -> bool:
    """True when the run's result is on disk: tested (eval.json with per-episode records) or failed
    for good (training diverged: failed.json). A result on another number of test episodes is an error."""
    folder = Path(job.dir)
    done = folder / "eval.json"
    if done.exists():
        try:
            old = json.loads(done.read_text())
        except (OSError, json.JSONDecodeError):
            return False
        if "per_episode" in old:
            if old.get("episodes") != job.episodes:
                raise UserError(f"{done}: tested on {old.get('episodes')} episodes, this grid tests on "
                                f"{job.episodes}; move that folder away or use another --out")
            return True
    return (folder / "failed.json").exists()


def duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"
