"""The paper's experiments (section 5) as one command: train, test, tabulate and draw.

    hppo-uav reproduce --budget smoke|paper|long --out results/paper [--backend local|ray] [--address HOST:PORT]

Three parts, read top to bottom:

- the grid: :func:`grid` turns a budget into run jobs for three experiments, "tables" (Tables 3-5,
  Figs. 9-12: H-PPO, PPO, SAC, DDPG, the planner's ceiling and the reactive controller on the three
  presets), "lr_sweep" (Fig. 8) and "speed_sweep" (Fig. 15); a job is what
  :func:`hppo_uav.experiments.targets.run_one` takes;
- the runner: :func:`run_jobs` hands the unfinished jobs to a pool of local processes or to Ray
  tasks; both call the same ``run_one`` on the same job, so a grid gives the same results on
  either. Each finished run writes ``OUT/runs/NAME/eval.json`` at once; a finished run is never
  started again, so a kill loses at most the runs in flight (and those resume from their checkpoints);
- the report: :func:`report` reads the runs of the grid and writes ``OUT/*.csv``, ``OUT/fig*.png``,
  ``OUT/fig14_*.gif``, the replay pages, the robustness section (flown at report time, each run's
  result kept in ``OUT/robustness/``) and ``OUT/REPORT.md``, with the paper's figures beside ours.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from hppo_uav.errors import UserError
from hppo_uav.experiments.targets import (
    BUDGETS,
    EVAL_ALGOS,
    PAPER_SUCCESS,
    cell_stats,
    fmt_ci,
    run_dir,
    run_one,
)
from hppo_uav.files import atomic_path, write_atomic
from hppo_uav.runlock import hold
from hppo_uav.stats import mean_ci95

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

# The paper's numbers (Tables 3-5; the success rates are targets.PAPER_SUCCESS). Range as printed:
# the paper says "km", which no unit makes fit a 1 km arena, so it is shown but not compared.
PAPER_RANGE = {"hppo": {"paper-5": 96, "paper-10": 141, "paper-15": 147},
               "ppo": {"paper-5": 144, "paper-10": 189, "paper-15": 194},
               "sac": {"paper-5": 161, "paper-10": 216, "paper-15": 224},
               "ddpg": {"paper-5": 192, "paper-10": 237, "paper-15": 263}}
PAPER_FLIGHT_TIME_S = {"hppo": {"paper-5": 128, "paper-10": 188, "paper-15": 196},
                       "ppo": {"paper-5": 192, "paper-10": 252, "paper-15": 259},
                       "sac": {"paper-5": 216, "paper-10": 284, "paper-15": 297},
                       "ddpg": {"paper-5": 256, "paper-10": 316, "paper-15": 351}}
PAPER_COMPUTE_S = {"hppo": {"paper-5": 1.64, "paper-10": 2.44, "paper-15": 2.54},
                   "ppo": {"paper-5": 2.46, "paper-10": 3.19, "paper-15": 3.14},
                   "sac": {"paper-5": 5.75, "paper-10": 6.68, "paper-15": 7.49},
                   "ddpg": {"paper-5": 3.21, "paper-10": 3.82, "paper-15": 4.37}}
"""The paper's "average calculation time", not defined there; ours is the controller time per episode."""
PAPER_FINAL_RETURN = {"paper-5": {"hppo": 137, "ppo": 129, "ddpg": 110}, "paper-10": {"hppo": 120},
                      "paper-15": {"hppo": 120}}
"""The reward each curve of Figs. 9-11 settles at, where the paper's text states it (section 5.3)."""
PAPER_BEST_LR = 0.001
"""Fig. 8: "the learning rate is set at 0.001 ... rises the fastest ... the highest" (no values given)."""
PAPER_TEST_EPISODES = 100


# -- the grid ------------------------------------------------------------------------------------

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
             value: float | None = None) -> dict[str, Any]:
    """One job for ``run_one``. The folder name depends only on what the run is (algorithm, tag,
    preset, budget, seed; for the controllers the test episodes), so a rerun finds it again."""
    if algo in EVAL_ALGOS:
        folder = runs / (f"{algo}-{scenario}" + ("" if episodes == TEST_EPISODES else f"-e{episodes}"))
        seed, steps, sets, tag = 0, 0, (), ""
    else:
        folder = run_dir(runs, algo, scenario, budget, seed, tag)
    return {"algo": algo, "scenario": scenario, "seed": seed, "budget": budget, "steps": steps,
            "episodes": episodes, "set": list(sets), "tag": tag, "threads": 1, "dir": str(folder),
            "name": folder.name, "experiment": experiment, "value": value}


def grid(budget: str, out: str | Path) -> list[dict[str, Any]]:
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


def unique_runs(jobs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One job per run folder (the first one met)."""
    seen: dict[str, dict[str, Any]] = {}
    for job in jobs:
        seen.setdefault(job["dir"], job)
    return list(seen.values())


# Rough cost of a run on one core (s), for the ETA and --dry-run: training steps per second and
# test time per episode, from the runs of scripts/hppo_ppo_results.sh and scripts/baselines_results.sh
# on a 2-core machine.
STEPS_PER_S = {"hppo": 6300.0, "ppo": 7000.0, "sac": 1200.0, "ddpg": 1800.0, "sb3-ppo": 3000.0}
TEST_S_PER_EPISODE = {"planner": 1.0, "reactive": 0.02}
START_S = 6.0


def estimate_s(job: dict[str, Any]) -> float:
    """Seconds one run takes on one core (a rough model; see STEPS_PER_S)."""
    test = job["episodes"] * TEST_S_PER_EPISODE.get(job["algo"], 0.03)
    return START_S + job["steps"] / STEPS_PER_S.get(job["algo"], 3000.0) + test


# -- the runner ----------------------------------------------------------------------------------

def finished(job: dict[str, Any]) -> bool:
    """True when the run's result is on disk: tested (eval.json with per-episode records) or failed
    for good (training diverged: failed.json). A result on another number of test episodes is an error."""
    folder = Path(job["dir"])
    done = folder / "eval.json"
    if done.exists():
        try:
            old = json.loads(done.read_text())
        except (OSError, json.JSONDecodeError):
            return False
        if "per_episode" in old:
            if old.get("episodes") != job["episodes"]:
                raise UserError(f"{done}: tested on {old.get('episodes')} episodes, this grid tests on "
                                f"{job['episodes']}; move that folder away or use another --out")
            return True
    return (folder / "failed.json").exists()


def _work(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job in a worker (either backend): the result, or why it failed. A diverged training
    (NonFiniteError: deterministic, a rerun diverges again) is recorded in failed.json and counts as
    finished; any other error is reported and the run is tried again next time."""
    from hppo_uav.learners.ppo import NonFiniteError

    t0 = time.perf_counter()
    outcome: dict[str, Any] = {"dir": job["dir"], "name": job["name"], "result": None, "error": None}
    try:
        outcome["result"] = run_one(job)
    except NonFiniteError as exc:
        outcome["error"] = f"diverged: {exc}"
        record = {k: job[k] for k in ("algo", "scenario", "seed", "budget", "steps", "set", "tag")}
        write_atomic(Path(job["dir"]) / "failed.json",
                      (json.dumps({**record, "error": str(exc), "kind": "diverged"}, indent=1) + "\n").encode())
    except Exception as exc:  # one run's failure must not stop the grid
        outcome["error"] = f"{type(exc).__name__}: {exc}"
    outcome["wall_s"] = time.perf_counter() - t0
    return outcome


RUN_FILES = ("eval.json", "failed.json", "config.json", "metrics.csv", "policy.json", "policy.safetensors")
"""What the report reads from a run folder; a Ray task sends these back, for clusters without a
shared file system."""


def _ray_work(job: dict[str, Any]) -> dict[str, Any]:
    outcome = _work(job)
    folder = Path(job["dir"])
    outcome["files"] = {n: (folder / n).read_bytes() for n in RUN_FILES if (folder / n).is_file()}
    return outcome


def _unpack(outcome: dict[str, Any]) -> None:
    """Write the files a Ray task sent back where they are missing (a node without our disk)."""
    folder = Path(outcome["dir"])
    for name, data in outcome.pop("files", {}).items():
        if not (folder / name).exists():
            write_atomic(folder / name, data)


def exit_with_parent(parent_pid: int, poll_s: float = 0.2) -> None:
    """Pool initializer: a watcher thread ends this worker within ``poll_s`` of its parent's death
    (a ``kill -9`` of ``reproduce`` leaves no run going on without it; its run resumes next time)."""
    import threading

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class LocalBackend:
    """A pool of spawned processes on this machine, one torch thread each."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def imap(self, jobs: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(self.workers, len(jobs)), initializer=exit_with_parent,
                                          initargs=(os.getpid(),)) as pool:
            yield from pool.imap_unordered(_work, jobs)

    def close(self) -> None:
        pass


ADDRESS = re.compile(r"^(ray://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


class RayBackend:
    """Ray tasks, one CPU each: a local Ray of ``workers`` CPUs, or the cluster at ``address``
    (``HOST:PORT``, ``ray://HOST:PORT`` for Ray Client, or ``auto``). Connects on construction, so
    a missing Ray or an unreachable cluster is a UserError before anything is written."""

    name = "ray"

    def __init__(self, workers: int, address: str | None = None) -> None:
        if address is not None and address != "auto" and not ADDRESS.match(address):
            raise UserError(f"--address {address!r}: expected HOST:PORT, ray://HOST:PORT or auto")
        try:
            import ray
        except ImportError:
            raise UserError("--backend ray: Ray is not installed (pip install 'ray>=2.9')") from None
        self.ray = ray
        # Ray's C++ core writes its connection retries straight to stderr: they are kept from the
        # terminal while connecting, and a cluster that does not answer fails after 5 s, not 20.
        quiet = {"RAY_BACKEND_LOG_LEVEL": "error"}
        if address is not None:
            quiet["RAY_gcs_server_port_wait_time_s"] = "5"
        kwargs: dict[str, Any] = {"logging_level": "ERROR", "log_to_driver": False}
        if address is None:
            kwargs.update(num_cpus=workers, include_dashboard=False)
        try:
            with _quiet_stderr(), _environ_defaults(quiet):
                ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            where = f"cannot reach the Ray cluster at {address}" if address else "cannot start a local Ray"
            detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(f"--backend ray: {where} ({detail})") from None

    def imap(self, jobs: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        task = self.ray.remote(num_cpus=1)(_ray_work)
        refs = [task.remote(job) for job in jobs]
        try:
            while refs:
                ready, refs = self.ray.wait(refs, num_returns=1)
                outcome = self.ray.get(ready[0])
                _unpack(outcome)
                yield outcome
        finally:
            for ref in refs:
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref)

    def close(self) -> None:
        self.ray.shutdown()


@contextlib.contextmanager
def _environ_defaults(values: dict[str, str]) -> Iterator[None]:
    """Set environment variables the user has not set, for the duration of the block."""
    added = [k for k in values if k not in os.environ]
    os.environ.update({k: values[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Send file descriptor 2 to a scratch file (C++ logging bypasses sys.stderr)."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no real stderr (e.g. captured in-process): nothing to hide
        yield
        return
    with tempfile.TemporaryFile() as scratch:
        os.dup2(scratch.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def open_backend(backend: str, workers: int, address: str | None = None) -> LocalBackend | RayBackend:
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if backend == "local":
        if address is not None:
            raise UserError("--address needs --backend ray")
        return LocalBackend(workers)
    if backend == "ray":
        return RayBackend(workers, address)
    raise UserError(f"--backend {backend!r}: must be local or ray")


class Display:
    """Runs done and to go, with an estimated time left, on stderr (nothing when quiet). The ETA
    weighs each run by :func:`estimate_s`: wall time so far x the estimated work left over the
    estimated work done in this session."""

    def __init__(self, todo: list[dict[str, Any]], done: int, workers: int, quiet: bool) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.left = {job["dir"]: estimate_s(job) for job in todo}
        self.cost_done = 0.0
        self.workers = workers
        self.t0 = time.perf_counter()
        self.quiet = quiet
        self.console = Console(stderr=True)
        self.bar = Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[status]}"), TimeElapsedColumn(), console=self.console,
                            disable=quiet)
        self.task = self.bar.add_task("runs", total=len(todo) + done, completed=done, status=self._status())

    def _status(self) -> str:
        to_go = len(self.left)
        running = min(self.workers, to_go)
        if not to_go:
            return "all done"
        work = sum(self.left.values())
        eta = (time.perf_counter() - self.t0) * work / self.cost_done if self.cost_done else work / self.workers
        return f"{to_go} to go, {running} running, about {_duration(eta)} left"

    def __enter__(self) -> Display:
        self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.stop()

    def finished(self, outcome: dict[str, Any]) -> None:
        self.cost_done += self.left.pop(outcome["dir"], 0.0)
        r = outcome["result"]
        if outcome["error"]:
            line = f"{outcome['name']}: FAILED ({outcome['error']})"
        else:
            line = (f"{outcome['name']}: success {100 * r['success_rate']:.1f} % on {r['episodes']} test "
                    f"episodes ({outcome['wall_s']:.0f} s)")
        if not self.quiet:
            self.bar.console.print(line, highlight=False)
        self.bar.update(self.task, advance=1, status=self._status())


def _duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def run_jobs(jobs: list[dict[str, Any]], backend: LocalBackend | RayBackend, quiet: bool = True,
             workers: int = 1) -> list[dict[str, Any]]:
    """Run every unfinished job once (one per folder); returns the outcomes of the runs made now."""
    runs = unique_runs(jobs)
    todo = [job for job in runs if not finished(job)]
    todo.sort(key=estimate_s, reverse=True)  # the longest first: the pool ends together
    outcomes: list[dict[str, Any]] = []
    with Display(todo, len(runs) - len(todo), workers, quiet) as display:
        if todo:
            for outcome in backend.imap(todo):
                outcomes.append(outcome)
                display.finished(outcome)
    return outcomes


# -- the report ----------------------------------------------------------------------------------

def _load(job: dict[str, Any]) -> dict[str, Any] | None:
    path = Path(job["dir"]) / "eval.json"
    if not path.is_file():
        return None
    r = json.loads(path.read_text())
    return r if "per_episode" in r else None


def _failed(job: dict[str, Any]) -> dict[str, Any] | None:
    path = Path(job["dir"]) / "failed.json"
    return json.loads(path.read_text()) if path.is_file() else None


def read_curve(folder: str | Path, column: str = "charts/episodic_return") -> tuple[list[float], list[float]]:
    """(global_step, value) of a run's metrics.csv, rows without a value (no episode ended) left out."""
    path = Path(folder) / "metrics.csv"
    if not path.is_file():
        return [], []
    steps, values = [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                step, value = float(row["global_step"]), float(row.get(column) or "nan")
            except (KeyError, ValueError):
                continue
            if value == value:
                steps.append(step)
                values.append(value)
    return steps, values


def final_return(folder: str | Path) -> float:
    """Mean episodic return over the last 10% of a run's steps (where its curve settles)."""
    steps, values = read_curve(folder)
    if not steps:
        return math.nan
    tail = [v for s, v in zip(steps, values, strict=True) if s >= 0.9 * steps[-1]]
    return sum(tail) / len(tail)


def band(folders: list[str], points: int = 100) -> dict[str, list[float]]:
    """Reward curves of several seeds on one step grid (linear interpolation inside each seed's
    logged range): mean and 95% Student-t band over the seeds at each step."""
    import numpy as np

    curves = [read_curve(f) for f in folders]
    curves = [(s, v) for s, v in curves if len(s) >= 1]
    if not curves:
        return {"step": [], "mean": [], "lo": [], "hi": [], "seeds": []}
    end = max(s[-1] for s, _ in curves)
    grid_steps = np.linspace(min(s[0] for s, _ in curves), end, points)
    rows = []
    for s, v in curves:
        y = np.interp(grid_steps, s, v)
        y[(grid_steps < s[0]) | (grid_steps > s[-1])] = np.nan
        rows.append(y)
    out: dict[str, list[float]] = {"step": grid_steps.tolist(), "mean": [], "lo": [], "hi": [], "seeds": []}
    for column in np.array(rows).T:
        m, lo, hi = mean_ci95(column)
        out["mean"].append(m)
        out["lo"].append(lo)
        out["hi"].append(hi)
        out["seeds"].append(int(np.isfinite(column).sum()))
    return out


def cell(results: list[dict[str, Any]], planner: dict[str, Any] | None, folders: list[str]) -> dict[str, Any]:
    """One method on one preset over its seeds: :func:`targets.cell_stats` (success, range, time,
    decision time, events, the optimality gap) and the final training return (mean, 95% CI)."""
    if not results:
        return {"seeds": 0}
    c = cell_stats(results, planner)
    fm, flo, fhi = mean_ci95([final_return(f) for f in folders])
    c.update(final_return=fm, final_return_lo=flo, final_return_hi=fhi)
    c["commits"] = " ".join(sorted({str(r.get("commit") or "not recorded") for r in results}))
    return c


@dataclass
class Collected:
    """The grid's results, grouped as the report needs them."""

    budget: Budget
    jobs: list[dict[str, Any]]
    results: dict[str, dict[str, Any]]
    """Run folder -> eval.json."""
    failed: dict[str, dict[str, Any]]
    """Run folder -> failed.json (diverged runs)."""

    def of(self, experiment: str, **match: Any) -> tuple[list[dict[str, Any]], list[str], int]:
        """Results, folders and failed count of the jobs of one experiment that match."""
        jobs = [j for j in self.jobs if j["experiment"] == experiment and all(j[k] == v for k, v in match.items())]
        done = [j for j in jobs if j["dir"] in self.results]
        return ([self.results[j["dir"]] for j in done], [j["dir"] for j in done],
                sum(j["dir"] in self.failed for j in jobs))

    @property
    def missing(self) -> list[str]:
        return [j["name"] for j in unique_runs(self.jobs)
                if j["dir"] not in self.results and j["dir"] not in self.failed]


def collect(budget: str, out: str | Path) -> Collected:
    jobs = grid(budget, Path(out).resolve())
    results, failed = {}, {}
    for job in unique_runs(jobs):
        r = _load(job)
        if r is not None:
            results[job["dir"]] = r
        elif (f := _failed(job)) is not None:
            failed[job["dir"]] = f
    return Collected(GRID_BUDGETS[budget], jobs, results, failed)


def _fmt(x: float, digits: int = 1) -> str:
    return "" if x is None or x != x else f"{x:,.{digits}f}"


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields or ["empty"])
        w.writeheader()
        for row in rows:
            w.writerow({k: (round(v, 4) if isinstance(v, float) and v == v else ("" if v != v else v))
                        for k, v in row.items()})
    return path


def _figure(width: float = 6.4, height: float = 4.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


COLORS = {"hppo": "tab:red", "ppo": "tab:blue", "sac": "tab:green", "ddpg": "tab:orange", "planner": "0.3",
          "reactive": "0.6"}


def _plot_band(ax, b: dict[str, list[float]], label: str, color: str | None = None) -> None:
    import numpy as np

    if not b["step"]:
        return
    x = np.array(b["step"])
    (line,) = ax.plot(x, b["mean"], label=label, color=color, lw=1.6)
    lo, hi = np.array(b["lo"], float), np.array(b["hi"], float)
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.any():
        ax.fill_between(x[ok], lo[ok], hi[ok], color=line.get_color(), alpha=0.2, lw=0)


def _no_data(ax, text: str = "no finished runs yet") -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4")


def _planner_outcomes(results: list[dict[str, Any]]) -> dict[str, float]:
    """The planner's plans solved / proved unsolvable / not found, for its row of a table (empty
    for other methods and for records of the earlier planner, which did not count them)."""
    outcomes = results[0].get("planner", {}).get("outcomes", {}) if results else {}
    return {f"plans_{o.replace(' ', '_')}": outcomes.get(o, math.nan) for o in ("solved", "unsolvable", "not found")}


def _tables(c: Collected, out: Path, files: list[Path]) -> dict[str, dict[str, dict[str, Any]]]:
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    for s in SCENARIOS:
        planner_rs, _, _ = c.of("tables", algo="planner", scenario=s)
        planner = planner_rs[0] if planner_rs else None
        cells[s] = {}
        rows = []
        for a in (*TABLE_ALGOS, *EVAL_ALGOS):
            rs, folders, n_failed = c.of("tables", algo=a, scenario=s)
            x = cell(rs, planner, folders if a not in EVAL_ALGOS else [])
            x["failed"] = n_failed
            cells[s][a] = x
            paper = PAPER_SUCCESS.get(a, {}).get(s)
            rows.append({"algorithm": a, "seeds": x["seeds"], "failed_runs": n_failed, "steps": x.get("steps", ""),
                         "test_episodes": x.get("test_episodes", ""), "success_pct": x.get("success_pct", math.nan),
                         "success_ci95_lo": x.get("success_lo", math.nan),
                         "success_ci95_hi": x.get("success_hi", math.nan), "ci_over": x.get("ci_over", ""),
                         "paper_success_pct": math.nan if paper is None else 100 * paper,
                         "ours_minus_paper_points": (x.get("success_pct", math.nan) - 100 * paper
                                                     if paper is not None else math.nan),
                         "range_m": x.get("range_m", math.nan),
                         "paper_range_as_printed": PAPER_RANGE.get(a, {}).get(s, math.nan),
                         "flight_time_s": x.get("flight_time_s", math.nan),
                         "paper_flight_time_s": PAPER_FLIGHT_TIME_S.get(a, {}).get(s, math.nan),
                         "decision_ms_per_episode": x.get("decision_ms_per_episode", math.nan),
                         "decision_us_per_step": x.get("decision_us_per_step", math.nan),
                         "paper_computation_time_s": PAPER_COMPUTE_S.get(a, {}).get(s, math.nan),
                         "gap_over_planner_pct": x.get("gap_pct", math.nan),
                         "gap_ci95_lo": x.get("gap_lo", math.nan), "gap_ci95_hi": x.get("gap_hi", math.nan),
                         "collision_per_1000": x.get("collision_per_1000", math.nan),
                         "out_of_bounds_per_1000": x.get("out_of_bounds_per_1000", math.nan),
                         "timeout_per_1000": x.get("timeout_per_1000", math.nan),
                         **_planner_outcomes(rs if a == "planner" else []),
                         "final_return": x.get("final_return", math.nan),
                         "final_return_ci95_lo": x.get("final_return_lo", math.nan),
                         "final_return_ci95_hi": x.get("final_return_hi", math.nan),
                         "paper_final_return": PAPER_FINAL_RETURN.get(s, {}).get(a, math.nan),
                         "trained_at_commits": x.get("commits", "")})
        files.append(_write_csv(out / f"table{TABLE_NUMBER[s]}_{s}.csv", rows))
    return cells


def _curves(c: Collected, out: Path, files: list[Path]) -> None:
    rows = []
    for s in SCENARIOS:
        fig = _figure()
        ax = fig.add_subplot()
        drawn = False
        for a in TABLE_ALGOS:
            _, folders, _ = c.of("tables", algo=a, scenario=s)
            b = band(folders)
            _plot_band(ax, b, f"{NAMES[a]} (n = {len(folders)})", COLORS[a])
            drawn |= bool(b["step"])
            rows += [{"scenario": s, "algorithm": a, "step": round(st), "mean_return": m, "ci95_lo": lo,
                      "ci95_hi": hi, "seeds": n}
                     for st, m, lo, hi, n in zip(b["step"], b["mean"], b["lo"], b["hi"], b["seeds"], strict=True)]
            paper = PAPER_FINAL_RETURN.get(s, {}).get(a)
            if paper is not None and b["step"]:
                ax.plot([0.8 * b["step"][-1], b["step"][-1]], [paper, paper], ls="--", color=COLORS[a], lw=1.2)
        if not drawn:
            _no_data(ax)
        ax.set(title=f"Fig. {CURVE_FIGURE[s]}: training return on {s} (dashed: the paper's stated final value)",
               xlabel="environment steps", ylabel="episodic return (mean, 95% band over seeds)")
        ax.title.set_fontsize(9)
        if drawn:
            ax.legend(fontsize=8)
        files.append(_save(fig, out / f"fig{CURVE_FIGURE[s]:02d}_reward_{s}.png"))
    files.append(_write_csv(out / "fig09-11_reward_curves.csv", rows))


def _sweep(c: Collected, experiment: str, values: tuple[float, ...]) -> list[dict[str, Any]]:
    rows = []
    for v in values:
        rs, folders, n_failed = c.of(experiment, value=v)
        x = cell(rs, None, folders)
        rows.append({"value": v, "seeds": x["seeds"], "failed_runs": n_failed,
                     "success_pct": x.get("success_pct", math.nan), "success_ci95_lo": x.get("success_lo", math.nan),
                     "success_ci95_hi": x.get("success_hi", math.nan), "ci_over": x.get("ci_over", ""),
                     "range_m": x.get("range_m", math.nan), "flight_time_s": x.get("flight_time_s", math.nan),
                     "final_return": x.get("final_return", math.nan),
                     "final_return_ci95_lo": x.get("final_return_lo", math.nan),
                     "final_return_ci95_hi": x.get("final_return_hi", math.nan), "folders": folders})
    return rows


def _errorbar(ax, xs, rows, color: str, label: str, fmt: str = "o-") -> None:
    import numpy as np

    m = np.array([r["success_pct"] for r in rows], float)
    lo = np.array([r["success_ci95_lo"] for r in rows], float)
    hi = np.array([r["success_ci95_hi"] for r in rows], float)
    # clipped at 0: at 100 % the Wilson bound can fall a rounding error below the mean
    err = np.clip(np.vstack([np.nan_to_num(m - lo), np.nan_to_num(hi - m)]), 0.0, None)
    ax.errorbar(xs, m, yerr=err, fmt=fmt, color=color, capsize=3, label=label)


def _csv_fields(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k not in ("value", "folders")}


def _lr_figure(c: Collected, out: Path, files: list[Path]) -> list[dict[str, Any]]:
    rows = _sweep(c, "lr_sweep", c.budget.learning_rates)
    fig = _figure(10.0, 4.0)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    drawn = False
    for r in rows:
        b = band(r["folders"])
        _plot_band(ax1, b, f"lr {r['value']:g} (n = {r['seeds']})")
        drawn |= bool(b["step"])
    if drawn:
        ax1.legend(fontsize=8)
    else:
        _no_data(ax1)
    ax1.set(title=f"Fig. 8: H-PPO training return on {SWEEP_SCENARIO} by learning rate",
            xlabel="environment steps", ylabel="episodic return (mean, 95% band)")
    done = [r for r in rows if r["seeds"]]
    if done:
        _errorbar(ax2, [r["value"] for r in done], done, COLORS["hppo"], "ours (95% CI)")
        ax2.set_xscale("log")
    else:
        _no_data(ax2)
    ax2.axvline(PAPER_BEST_LR, ls="--", color="0.4", label=f"paper's best ({PAPER_BEST_LR:g})")
    ax2.set(title="success on the test scenarios", xlabel="learning rate (both levels)", ylabel="success %")
    ax2.legend(fontsize=8)
    for ax in (ax1, ax2):
        ax.title.set_fontsize(9)
    files.append(_save(fig, out / "fig08_lr_sweep.png"))
    files.append(_write_csv(out / "fig08_lr_sweep.csv",
                            [{"learning_rate": r["value"], **_csv_fields(r), "paper_best_learning_rate": PAPER_BEST_LR}
                             for r in rows]))
    return rows


def _speed_figure(c: Collected, out: Path, files: list[Path]) -> list[dict[str, Any]]:
    rows = _sweep(c, "speed_sweep", c.budget.max_speeds_mps)
    fig = _figure()
    ax = fig.add_subplot()
    done = [r for r in rows if r["seeds"]]
    if done:
        _errorbar(ax, [r["value"] for r in done], done, COLORS["hppo"], "H-PPO, ours (95% CI)")
        ax.legend(fontsize=8)
    else:
        _no_data(ax)
    ax.set(title=f"Fig. 15: success against maximum speed, H-PPO on {SWEEP_SCENARIO}\n(the paper gives this "
                 "figure without numbers: 'decreases somewhat, not by much')",
           xlabel="maximum speed (m/s)", ylabel="success % on the test scenarios", ylim=(0, 100))
    ax.title.set_fontsize(9)
    files.append(_save(fig, out / "fig15_success_vs_speed.png"))
    files.append(_write_csv(out / "fig15_success_vs_speed.csv",
                            [{"max_speed_mps": r["value"], **_csv_fields(r)} for r in rows]))
    return rows


def _threats_figure(cells: dict[str, dict[str, dict[str, Any]]], out: Path, files: list[Path]) -> None:
    fig = _figure(8.4, 4.4)
    ax = fig.add_subplot()
    xs = [THREATS[s] for s in SCENARIOS]
    rows = []
    for a in (*TABLE_ALGOS, *EVAL_ALGOS):
        ours = [{"success_pct": cells[s][a].get("success_pct", math.nan),
                 "success_ci95_lo": cells[s][a].get("success_lo", math.nan),
                 "success_ci95_hi": cells[s][a].get("success_hi", math.nan)} for s in SCENARIOS]
        _errorbar(ax, xs, ours, COLORS[a], f"{NAMES[a]}, ours", "o-" if a in TABLE_ALGOS else "s:")
        if a in PAPER_SUCCESS:
            ax.plot(xs, [100 * PAPER_SUCCESS[a][s] for s in SCENARIOS], "x--", color=COLORS[a], alpha=0.7,
                    label=f"{NAMES[a]}, paper")
        for s, o in zip(SCENARIOS, ours, strict=True):
            paper = PAPER_SUCCESS.get(a, {}).get(s)
            rows.append({"threats": THREATS[s], "scenario": s, "algorithm": a, **o,
                         "paper_success_pct": math.nan if paper is None else 100 * paper})
    ax.set(title="Fig. 12: success against the number of threats (crosses, dashed: the paper)",
           xlabel="threats", ylabel="success % on the test scenarios", ylim=(0, 100), xticks=xs)
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    files.append(_save(fig, out / "fig12_success_vs_threats.png"))
    files.append(_write_csv(out / "fig12_success_vs_threats.csv", rows))


def _has_policy(folder: str) -> bool:
    """Whether a run's policy is on disk: a record carried from another grid (eval.json, config.json
    and metrics.csv alone) has none, so it cannot be flown again."""
    return (Path(folder) / "policy.json").is_file()


def _best(c: Collected, algo: str, scenario: str, flown: bool = False) -> tuple[dict[str, Any], str, int] | None:
    """The best finished run of a method on a preset by test success (ties: the lowest seed): its
    eval.json, its folder and how many runs it was chosen from; None if none finished (``flown``:
    only runs whose policy is on disk count)."""
    rs, folders, _ = c.of("tables", algo=algo, scenario=scenario)
    if flown:
        keep = [j for j, f in enumerate(folders) if _has_policy(f)]
        rs, folders = [rs[j] for j in keep], [folders[j] for j in keep]
    if not rs:
        return None
    best = max(range(len(rs)), key=lambda j: (rs[j]["success_rate"], -rs[j]["seed"]))
    return rs[best], folders[best], len(rs)


def _shown_episode(c: Collected, scenario: str) -> int:
    """The test episode of Figs. 13-14 and the replays: the first that the best H-PPO run arrives in."""
    best = _best(c, "hppo", scenario)
    events = best[0]["per_episode"]["event"] if best else []
    return events.index("arrival") if "arrival" in events else 0


def _flights(c: Collected, out: Path, files: list[Path]) -> list[str]:
    """Figs. 13-14: the first test flight that arrives, of the best H-PPO run of each preset."""
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_gif, save_png

    notes = []
    for s in SCENARIOS:
        found = _best(c, "hppo", s, flown=True)
        png, gif = out / f"fig13_{s}.png", out / f"fig14_{s}.gif"
        if found is None:
            notes.append(f"{s}: no finished H-PPO run")
            for p in (png, gif):
                p.unlink(missing_ok=True)
            continue
        result, folder, n = found
        j = _shown_episode(c, s)
        policy = TrainedPolicy.load(folder)
        flight = fly(ManeuverEnv(s, config=policy.world), policy, seed=TEST_SEED_BASE + j)
        files += [save_png(flight, png), save_gif(flight, gif)]
        notes.append(f"{s}: seed {result['seed']} (the best of {n} by success), test episode {j} "
                     f"(test seed 2^32 + {j}): {flight.event} after {flight.flight_time_s:.0f} s, "
                     f"{flight.path_length_m:.0f} m")
    return notes


REPLAY_METHODS = (*TABLE_ALGOS, "planner", "reactive")
"""The methods of each preset's replay page, in the order of its flights."""


def _replays(c: Collected, out: Path, files: list[Path]) -> list[list[str]]:
    """One replay page per preset (``replay_PRESET.html``): the best finished run of each method
    and the two controllers, on the test episode of Figs. 13-14. Returns the report's table rows,
    one link per method and preset (``#focus=N`` opens the page focused on that method's flight)."""
    from hppo_uav.learners.policy import TrainedPolicy
    from hppo_uav.replays import Flyer, fly_replay, write_page

    rows = []
    for s in SCENARIOS:
        j = _shown_episode(c, s)
        entries, cells = [], []
        for algo in REPLAY_METHODS:
            if algo in TABLE_ALGOS:
                found = _best(c, algo, s, flown=True)
                if found is None:
                    cells.append("record only, no policy on disk" if _best(c, algo, s) else "no finished run")
                    continue
                flyer = Flyer(algo, f"{NAMES[algo]} (seed {found[0]['seed']})", TrainedPolicy.load(found[1]))
            else:
                flyer = Flyer(algo, NAMES[algo])
            entries.append(fly_replay(flyer, s, j))
            f = entries[-1].flight
            cells.append(f"[{f.event.replace('_', ' ')}, {f.flight_time_s:.0f} s](replay_{s}.html#focus="
                         f"{len(entries) - 1})")
        page = write_page(entries, s, j, out / f"replay_{s}.html")
        files.append(page)
        rows.append([s, str(j), *cells])
    return rows


ROBUSTNESS_WIND_MPS = (0.0, 3.0, 6.0)
"""The robustness section's wind levels (m/s; cruise is 15 m/s)."""
ROBUSTNESS_RAY_NOISE_FRAC = 0.1
"""Its one ray-noise level (Gaussian, as a fraction of the ray's range), in still air."""


def _robustness_of(c: Collected, algo: str, scenario: str) -> tuple[str, str] | None:
    """The run of a method that the robustness section flies, (its folder, its label): for a learner
    its best run as ``_best`` picks it; None if none finished."""
    if algo in TABLE_ALGOS:
        found = _best(c, algo, scenario, flown=True)
        return None if found is None else (found[1], f"{NAMES[algo]} (seed {found[0]['seed']})")
    rs, folders, _ = c.of("tables", algo=algo, scenario=scenario)
    return None if not rs else (folders[0], NAMES[algo])


def _robustness_levels(folder: str, algo: str, scenario: str, episodes: int, cache: Path) -> list[dict[str, Any]]:
    """Success with its 95 % Wilson interval at each wind level and at the ray-noise level, for one run
    on the first ``episodes`` test scenarios; read from ``cache`` when it holds this run's result
    (same eval.json, episodes and levels), else flown and written there."""
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.evaluation import TEST_SEED_BASE
    from hppo_uav.robustness import sweep, sweep_rows

    key = {"eval_sha256": hashlib.sha256((Path(folder) / "eval.json").read_bytes()).hexdigest(),
           "episodes": episodes, "wind_mps": list(ROBUSTNESS_WIND_MPS), "ray_noise_frac": ROBUSTNESS_RAY_NOISE_FRAC}
    if cache.is_file():
        with contextlib.suppress(OSError, json.JSONDecodeError, KeyError):
            old = json.loads(cache.read_text())
            if old["key"] == key:
                return old["rows"]
    if algo in TABLE_ALGOS:
        from hppo_uav.learners.policy import TrainedPolicy

        policy = TrainedPolicy.load(folder)
        base = policy.world

        def controller(env):
            return policy
    else:
        from hppo_uav.controllers import baseline_controller

        base = ManeuverEnv(scenario).config

        def controller(env):
            return baseline_controller(algo, env)

    def make_env(world):
        return ManeuverEnv(scenario, config=world)

    rows = [{"disturbance": "wind_mps", **r} for r in sweep_rows(
        sweep(make_env, base, controller, "wind_mps", list(ROBUSTNESS_WIND_MPS), episodes, TEST_SEED_BASE))]
    rows += [{"disturbance": "ray_noise_frac", **r} for r in sweep_rows(
        sweep(make_env, base, controller, "ray_noise_frac", [ROBUSTNESS_RAY_NOISE_FRAC], episodes, TEST_SEED_BASE))]
    cache.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(cache, json.dumps({"key": key, "rows": rows}, indent=1).encode())
    return rows


def _robustness(c: Collected, out: Path, files: list[Path]) -> list[list[str]]:
    """The robustness section: every method (the learners' best runs, the two controllers) on the
    same first test scenarios at each wind level and at one ray-noise level; per preset a CSV
    (``robustness_PRESET.csv``) and a PNG of success against wind. Each run's levels are kept in
    ``OUT/robustness/NAME.json``, so a report again flies only new runs. Returns the table rows."""
    episodes = c.budget.robustness_episodes
    table = []
    for s in SCENARIOS:
        rows, lines = [], {}
        for algo in REPLAY_METHODS:
            found = _robustness_of(c, algo, s)
            if found is None:
                continue
            folder, label = found
            levels = _robustness_levels(folder, algo, s, episodes, out / "robustness" / f"{Path(folder).name}.json")
            for r in levels:
                rows.append({"algorithm": algo, "run": Path(folder).name, "disturbance": r["disturbance"],
                             "level": r["level"], "episodes": episodes, "success_pct": 100 * r["success_rate"],
                             "success_ci95_lo": 100 * r["success_ci95"][0],
                             "success_ci95_hi": 100 * r["success_ci95"][1],
                             **{f"{e}_pct": 100 * n / episodes for e, n in sorted(r["events"].items())
                                if e != "arrival"}})
            lines[algo] = (label, [r for r in rows if r["algorithm"] == algo])
            cell = {(r["disturbance"], r["level"]): fmt_ci(r["success_pct"], r["success_ci95_lo"],
                                                           r["success_ci95_hi"]) for r in lines[algo][1]}
            table.append([s, label, *(cell[("wind_mps", w)] for w in ROBUSTNESS_WIND_MPS),
                          cell[("ray_noise_frac", ROBUSTNESS_RAY_NOISE_FRAC)]])
        fig = _figure(6.4, 3.8)
        ax = fig.add_subplot()
        for k, (algo, (label, mine)) in enumerate(lines.items()):
            wind = [r for r in mine if r["disturbance"] == "wind_mps"]
            shift = 0.08 * (k - (len(lines) - 1) / 2)  # side by side, so that equal points do not hide each other
            _errorbar(ax, [r["level"] + shift for r in wind], wind, COLORS[algo], label,
                      "o-" if algo in TABLE_ALGOS else "s:")
        if not lines:
            _no_data(ax)
        ax.set(title=f"{s}: success against wind, {episodes} test scenarios per level",
               xlabel="wind m/s (the methods drawn a little apart)",
               ylabel="success % (95% CI)", ylim=(0, 102), xticks=list(ROBUSTNESS_WIND_MPS))
        ax.title.set_fontsize(9)
        if lines:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        files.append(_save(fig, out / f"robustness_{s}.png"))
        files.append(_write_csv(out / f"robustness_{s}.csv", rows))
    return table


def _git_state() -> str:
    from hppo_uav.learners.train import git_commit

    commit = git_commit()
    try:
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=5, cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        dirty = ""
    return commit + (" (with uncommitted changes)" if dirty and commit != "unknown" else "")


def _differences(c: Collected, cells, lr_rows, speed_rows) -> list[str]:
    """Where ours differs from the paper, read off the numbers."""
    lines = []
    for s in SCENARIOS:
        for a in TABLE_ALGOS:
            x, paper = cells[s][a], 100 * PAPER_SUCCESS[a][s]
            if not x["seeds"]:
                lines.append(f"- {s}, {NAMES[a]}: no finished run.")
                continue
            m, lo, hi = x["success_pct"], x["success_lo"], x["success_hi"]
            where = "above" if m > paper else "below"
            inside = ("the paper's value lies inside our 95% interval" if lo == lo and lo <= paper <= hi
                      else "the paper's value lies outside our 95% interval" if lo == lo else "no interval")
            t = x["flight_time_s"]
            time_text = (f"; flight time {t:.0f} s against the paper's {PAPER_FLIGHT_TIME_S[a][s]} s" if t == t
                         else "; no flight arrived")
            lines.append(f"- {s}, {NAMES[a]}: success {m:.1f} % against the paper's {paper:.0f} %, "
                         f"{abs(m - paper):.1f} points {where} ({inside}){time_text}.")
    for s in SCENARIOS:
        if all(cells[s][a]["seeds"] for a in TABLE_ALGOS):
            rank = sorted(TABLE_ALGOS, key=lambda a: -cells[s][a]["success_pct"])
            text = NAMES[rank[0]]
            for prev, a in itertools.pairwise(rank):
                text += (" = " if cells[s][a]["success_pct"] == cells[s][prev]["success_pct"] else " > ") + NAMES[a]
            same = text == "H-PPO > PPO > SAC > DDPG"
            lines.append(f"- {s}, the order by success: ours {text}; the paper's H-PPO > PPO > SAC > DDPG "
                         f"({'the same' if same else 'not the same'}).")
    hp = [cells[s]["hppo"].get("success_pct", math.nan) for s in SCENARIOS]
    if all(v == v for v in hp):
        trend = "falls, as in the paper" if hp[0] > hp[1] > hp[2] else "does not fall steadily, as the paper's does"
        lines.append(f"- H-PPO from 5 to 10 to 15 threats: ours {hp[0]:.1f} / {hp[1]:.1f} / {hp[2]:.1f} %, the "
                     f"paper's 80 / 67 / 58 %: ours {trend}.")
    for s in SCENARIOS:
        for a, paper in PAPER_FINAL_RETURN[s].items():
            f = cells[s][a].get("final_return", math.nan)
            if f == f:
                lines.append(f"- Fig. {CURVE_FIGURE[s]}, {NAMES[a]} on {s}: final training return {f:.1f} against the "
                             f"paper's stated {paper} ({f - paper:+.1f}).")
    done = [r for r in lr_rows if r["seeds"]]
    if done:
        by_return = [r for r in done if r["final_return"] == r["final_return"]]
        best_s = max(done, key=lambda r: r["success_pct"])
        text = f"- Fig. 8: the paper's best learning rate is {PAPER_BEST_LR:g}; ours has the highest test success at "
        text += f"{best_s['value']:g} ({best_s['success_pct']:.1f} %)"
        if by_return:
            best_r = max(by_return, key=lambda r: r["final_return"])
            text += f" and the highest final return at {best_r['value']:g} ({best_r['final_return']:.1f})"
        tried = ", ".join(f"{r['value']:g}" for r in done)
        text += f" (of {tried})."
        lines.append(text)
        failed = [r for r in lr_rows if r["failed_runs"]]
        for r in failed:
            lines.append(f"- Fig. 8: at learning rate {r['value']:g}, {r['failed_runs']} run(s) diverged "
                         "(non-finite loss); they are left out of the mean.")
    done = [r for r in speed_rows if r["seeds"]]
    if len(done) >= 2:
        first, last = done[0], done[-1]
        lines.append(f"- Fig. 15: from {first['value']:g} to {last['value']:g} m/s our H-PPO success goes "
                     f"{first['success_pct']:.1f} -> {last['success_pct']:.1f} % "
                     f"({last['success_pct'] - first['success_pct']:+.1f} points); the paper's text says it "
                     "decreases somewhat, not by much (its figure gives no numbers we can read).")
    b = c.budget
    lines.append(f"- Test episodes: ours {b.episodes} per run on fixed test seeds, the same for every method; the "
                 f"paper's {PAPER_TEST_EPISODES}, seeds not stated.")
    lines.append("- Range: the paper prints 96-263 \"km\" in a 1 km x 0.6 km arena, where the straight line from "
                 "start to target is about 850-1000 m; no unit makes these comparable with ours, so they are shown "
                 "as printed and not compared.")
    lines.append("- Computation time: the paper's 1.6-7.5 s per test is not defined; ours is the controller's wall "
                 "time per episode (ms), a different quantity.")
    lines.append("")
    lines.append("Why they differ, as far as the runs can tell: `docs/reproduce.md` of the project, section \"Why our "
                 "figures differ from the paper's\", which cites the paper budget's report.")
    return lines


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A markdown table and the blank line after it."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(r) + " |" for r in rows),
            ""]


def report(budget: str, out: str | Path, command: str, backend: str = "local", workers: int = 1,
           wall_s: float | None = None, beside: str | Path | None = None) -> list[Path]:
    """Write the CSV files, figures and REPORT.md of the grid's finished runs into ``out``; returns
    the files written (REPORT.md last). ``beside``: another grid's folder, whose success per method
    and preset gets a table beside this grid's."""
    out = Path(out)
    c = collect(budget, out)
    files: list[Path] = []
    cells = _tables(c, out, files)
    _curves(c, out, files)
    lr_rows = _lr_figure(c, out, files)
    speed_rows = _speed_figure(c, out, files)
    _threats_figure(cells, out, files)
    flight_notes = _flights(c, out, files)
    replay_rows = _replays(c, out, files)
    robustness_rows = _robustness(c, out, files)
    files.append(_write_csv(out / "runs.csv", _run_rows(c)))
    _copy_records(c, out)
    lines = _header(c, command, backend, workers, wall_s)
    lines += _table_section(cells)
    if beside is not None:
        lines += _beside_section(cells, Path(beside))
    lines += ["## Fig. 8: learning rate (H-PPO, both levels, on paper-5)", "", "![Fig. 8](fig08_lr_sweep.png)", "",
              "CSV: [fig08_lr_sweep.csv](fig08_lr_sweep.csv)", ""]
    lines += _md_table(["learning rate", "seeds", "success % (95% CI)", "final training return (95% CI)"],
                       [[f"{r['value']:g}", _seeds(r["seeds"], r["failed_runs"]),
                         fmt_ci(r["success_pct"], r["success_ci95_lo"], r["success_ci95_hi"]),
                         fmt_ci(r["final_return"], r["final_return_ci95_lo"], r["final_return_ci95_hi"])]
                        for r in lr_rows])
    lines += ["## Figs. 9-11: training return per algorithm", "",
              "Each run's `charts/episodic_return` (the world's reward summed over an episode, before scaling; our "
              "learners log the mean over the episodes that ended in an iteration, SB3's the mean of the last 100), "
              "put on a common step grid by linear interpolation; the line is the mean over seeds, the band its 95% "
              "Student-t interval. The paper's x axis is training rounds of 600 steps.", ""]
    lines += [f"![Fig. {CURVE_FIGURE[s]}](fig{CURVE_FIGURE[s]:02d}_reward_{s}.png)\n" for s in SCENARIOS]
    lines += ["CSV: [fig09-11_reward_curves.csv](fig09-11_reward_curves.csv)", "",
              "## Fig. 12: success against the number of threats", "", "![Fig. 12](fig12_success_vs_threats.png)",
              "", "CSV: [fig12_success_vs_threats.csv](fig12_success_vs_threats.csv)", "",
              "## Figs. 13-14: flights of the best H-PPO run of each preset", ""]
    lines += [f"- {n}" for n in flight_notes]
    lines.append("")
    lines += [f"![Fig. 13, {s}](fig13_{s}.png) ![Fig. 14, {s}](fig14_{s}.gif)\n" for s in SCENARIOS
              if (out / f"fig13_{s}.png").exists()]
    lines += ["## Replays: each method's flight on the same test scenario", "",
              "Interactive pages (open in a browser; self-contained, no network): the best run of each method "
              "(by test success) and the two controllers fly the test episode of Figs. 13-14; each link opens the "
              "preset's page focused on that method's flight (its rays, sub-goals, reward terms). Made by this "
              "report; one flight is made with `hppo-uav replay RUN --scenario PRESET --seed EPISODE "
              "--compare planner,reactive --out flight.html` (docs/replay.md).", ""]
    lines += _md_table(["preset", "test episode", *(NAMES[a] for a in REPLAY_METHODS)], replay_rows)
    lines += ["## Robustness: each method in wind and with noisy rays", "",
              f"The best run of each learner (by test success) and the two controllers, each on the same first "
              f"{c.budget.robustness_episodes} test scenarios of the tables at each level; one disturbance at a time, "
              "all others off (the runs were trained and tested without any). Wind: a constant wind of that speed, "
              f"its direction drawn per episode (cruise is 15 m/s); ray noise: Gaussian, standard deviation "
              f"{ROBUSTNESS_RAY_NOISE_FRAC:g} of the true range, on each ray that sees a threat, "
              "in still air. Success % with its 95% Wilson interval over the episodes; what each disturbance "
              "models: docs/robustness.md. One method's sweep is made with `hppo-uav evaluate RUN --sweep "
              f"wind_mps={','.join(f'{w:g}' for w in ROBUSTNESS_WIND_MPS)} --episodes "
              f"{c.budget.robustness_episodes}`.", ""]
    lines += [f"![Robustness, {s}](robustness_{s}.png)\n" for s in SCENARIOS]
    lines += ["CSV: " + ", ".join(f"[robustness_{s}.csv](robustness_{s}.csv)" for s in SCENARIOS), ""]
    lines += _md_table(["preset", "method", *(f"wind {w:g} m/s" for w in ROBUSTNESS_WIND_MPS),
                        f"ray noise {ROBUSTNESS_RAY_NOISE_FRAC:g}"], robustness_rows)
    lines += ["## Fig. 15: success against the maximum speed (H-PPO on paper-5)", "",
              "![Fig. 15](fig15_success_vs_speed.png)", "",
              "CSV: [fig15_success_vs_speed.csv](fig15_success_vs_speed.csv)", ""]
    lines += _md_table(["max speed m/s", "seeds", "success % (95% CI)", "range m", "flight time s"],
                       [[f"{r['value']:g}", _seeds(r["seeds"], r["failed_runs"]),
                         fmt_ci(r["success_pct"], r["success_ci95_lo"], r["success_ci95_hi"]),
                         _fmt(r["range_m"], 0), _fmt(r["flight_time_s"], 0)] for r in speed_rows])
    lines += ["## Where we differ from the paper", "", *_differences(c, cells, lr_rows, speed_rows), ""]
    if c.missing or c.failed:
        lines += ["## Runs not in these numbers", ""]
        lines += [f"- {Path(d).name}: diverged ({f.get('error', '')})" for d, f in c.failed.items()]
        if c.missing:
            lines.append(f"- not finished yet: {', '.join(c.missing)}")
        lines.append("")
    lines += ["## Files", "", "Every run of the grid is listed in [runs.csv](runs.csv); each run's folder is "
              "`runs/NAME/`, and `records/NAME/` keeps its `eval.json`, `config.json` and `metrics.csv` alone "
              "(small enough to keep in git).", ""]
    lines += [f"- [{p.name}]({p.name})" for p in files]
    path = out / "REPORT.md"
    write_atomic(path, ("\n".join(lines) + "\n").encode())
    return [*files, path]


def _beside_section(cells: dict[str, dict[str, dict[str, Any]]], beside: Path) -> list[str]:
    """Success per method and preset in this grid beside another grid's (its table CSVs), e.g. the
    first grid, trained with the first (untuned) defaults."""
    import csv

    lines = [f"## This grid beside the grid in `{beside}`", ""]
    header_lines = (beside / "REPORT.md").read_text().splitlines()[:8] if (beside / "REPORT.md").is_file() else []
    made = next((x[2:] for x in header_lines if x.startswith("- commit: ")), "commit: not stated")
    lines += [f"Its report says {made}. Success % on the same {TEST_EPISODES:,} test scenarios, mean over seeds "
              "with the 95% interval; its figures are in its own REPORT.md.", ""]
    rows = []
    for s in SCENARIOS:
        path = beside / f"table{TABLE_NUMBER[s]}_{s}.csv"
        theirs = {}
        if path.is_file():
            with path.open(newline="") as f:
                theirs = {r["algorithm"]: r for r in csv.DictReader(f)}
        for a in (*TABLE_ALGOS, *EVAL_ALGOS):
            x, t = cells[s][a], theirs.get(a)
            now = fmt_ci(x["success_pct"], x["success_lo"], x["success_hi"]) if x["seeds"] else "not run"
            then = "" if t is None or not t.get("success_pct") else fmt_ci(
                float(t["success_pct"]), float(t["success_ci95_lo"] or "nan"), float(t["success_ci95_hi"] or "nan"))
            seeds_then = t.get("seeds", "") if t else ""
            rows.append([s, NAMES[a], _seeds(x["seeds"], x["failed"]) if x["seeds"] else "0", now, seeds_then, then])
    lines += _md_table(["preset", "method", "seeds", "success % here", "seeds there", "success % there"], rows)
    return lines


def _seeds(n: int, failed: int) -> str:
    return str(n) + (f" (+{failed} diverged)" if failed else "")


def _header(c: Collected, command: str, backend: str, workers: int, wall_s: float | None) -> list[str]:
    import torch

    b = c.budget
    took = f"; this invocation took {_duration(wall_s)}" if wall_s is not None else ""
    lines = [f"# Reproduction of Wang et al. 2025 (Processes 13(2), 357), budget `{b.name}`", "",
             f"Generated by `{command}`; do not edit by hand, run the command again (finished runs are kept).", "",
             f"- commit: {_git_state()}",
             f"- machine: {platform.node()}, {os.cpu_count()} cores, {platform.platform()}, Python "
             f"{platform.python_version()}, torch {torch.__version__}",
             f"- date: {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; backend {backend}, {workers} "
             f"worker{'s' * (workers != 1)}{took}",
             f"- runs: {len(c.results)} done, {len(c.failed)} diverged, {len(c.missing)} not finished, of "
             f"{len(unique_runs(c.jobs))}; training time of the finished runs, summed: "
             f"{_duration(sum(r.get('train_s', 0.0) for r in c.results.values()))}",
             f"- budget: {', '.join(f'{s} {b.steps[s]:,} steps' for s in SCENARIOS)}; seeds "
             f"{list(b.on_policy_seeds)} for H-PPO and PPO, {list(b.off_policy_seeds)} for SAC and DDPG, "
             f"{list(b.sweep_seeds)} per sweep value; every run tested on the same {b.episodes} held-out scenarios "
             f"(test seeds 2^32 .. 2^32 + {b.episodes - 1}; training layouts are drawn from 32-bit seeds, so "
             "never one of these)",
             "- success: mean over seeds with its 95% Student-t interval (one run: the 95% Wilson interval over "
             "its test episodes); range and flight time: of the flights that arrived; gap: how much longer the path "
             "is than the planner's, on the test scenarios both arrived in where the planner's path came from its "
             "near-optimal first search", ""]
    if b.name == "smoke":
        lines += ["> **Smoke budget**: a few thousand steps per run and a handful of test episodes. It checks that "
                  "every table and figure is made; its numbers say nothing about the methods.", ""]
    return lines


def _table_section(cells: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    from hppo_uav.world.scenario import load_scenario

    header = ["method", "seeds", "steps", "success % (95% CI)", "paper %", "range m", "paper range (as printed)",
              "flight time s", "paper s", "decision ms / episode", "paper computation s",
              "path over the planner's % (95% CI)", "final training return", "made at commit"]
    lines = ["## Tables 3-5: every method on the same test scenarios", "",
             "The last column names the commit each row's records name (the commit that trained the runs; "
             "for the planner and the reactive controller, the one that tested them). \"not recorded\": a record "
             "carried over from an earlier grid, made before records named their commit.", ""]
    for s in SCENARIOS:
        spec = load_scenario(s)
        n = TABLE_NUMBER[s]
        lines += [f"### Table {n}: {s} ({spec.n_static} static threats, {spec.n_moving} moving)", "",
                  f"CSV: [table{n}_{s}.csv](table{n}_{s}.csv)", ""]
        rows = []
        for a in (*TABLE_ALGOS, *EVAL_ALGOS):
            x = cells[s][a]
            paper = PAPER_SUCCESS.get(a, {}).get(s)
            row = [NAMES[a], _seeds(x["seeds"], x["failed"])] + [""] * (len(header) - 2)
            row[4] = "" if paper is None else f"{100 * paper:.0f}"
            row[6] = str(PAPER_RANGE.get(a, {}).get(s, ""))
            row[8] = str(PAPER_FLIGHT_TIME_S.get(a, {}).get(s, ""))
            row[10] = str(PAPER_COMPUTE_S.get(a, {}).get(s, ""))
            if x["seeds"]:
                row[2] = f"{x['steps']:,}" if a not in EVAL_ALGOS else ""
                row[3] = fmt_ci(x["success_pct"], x["success_lo"], x["success_hi"])
                row[5] = _fmt(x["range_m"], 0)
                row[7] = _fmt(x["flight_time_s"], 0)
                row[9] = _fmt(x["decision_ms_per_episode"], 1)
                row[11] = fmt_ci(x["gap_pct"], x["gap_lo"], x["gap_hi"])
                row[12] = _fmt(x["final_return"], 1)
                row[13] = x.get("commits", "")
            if a in PAPER_FINAL_RETURN[s]:
                row[12] += f" (paper {PAPER_FINAL_RETURN[s][a]})"
            rows.append(row)
        lines += _md_table(header, rows)
    return lines


def _run_rows(c: Collected) -> list[dict[str, Any]]:
    rows = []
    for job in unique_runs(c.jobs):
        r = c.results.get(job["dir"])
        rows.append({"name": job["name"], "algorithm": job["algo"], "scenario": job["scenario"], "seed": job["seed"],
                     "tag": job["tag"], "settings": " ".join(job["set"]), "steps": r["steps"] if r else "",
                     "test_episodes": r["episodes"] if r else "", "success_pct": 100 * r["success_rate"] if r else "",
                     "train_s": r.get("train_s", "") if r else "",
                     "status": "done" if r else ("diverged" if job["dir"] in c.failed else "not finished")})
    return rows


def _copy_records(c: Collected, out: Path) -> None:
    for job in unique_runs(c.jobs):
        src = Path(job["dir"])
        if job["dir"] not in c.results and job["dir"] not in c.failed:
            continue
        for name in ("eval.json", "failed.json", "config.json", "metrics.csv"):
            if (src / name).is_file():
                (out / "records" / src.name).mkdir(parents=True, exist_ok=True)
                shutil.copy2(src / name, out / "records" / src.name / name)


# -- the command ---------------------------------------------------------------------------------

def command_line(budget: str, out: str, backend: str, address: str | None, workers: int | None) -> str:
    parts = ["hppo-uav", "reproduce", "--budget", budget, "--out", str(out)]
    if backend != "local":
        parts += ["--backend", backend]
    if address:
        parts += ["--address", address]
    if workers is not None:
        parts += ["--workers", str(workers)]
    return " ".join(parts)


def plan(budget: str, out: str | Path, workers: int) -> str:
    """What --dry-run prints: runs per experiment, how many are done, and a cost estimate."""
    jobs = grid(budget, Path(out).resolve())
    lines = [f"{'experiment':<12} {'runs':>5} {'done':>5} {'estimated core-hours left':>26}"]
    seen: set[str] = set()
    total = 0.0
    for experiment in ("tables", "lr_sweep", "speed_sweep"):
        mine = [j for j in jobs if j["experiment"] == experiment and j["dir"] not in seen]
        seen.update(j["dir"] for j in mine)
        left = [j for j in mine if not finished(j)]
        cost = sum(estimate_s(j) for j in left)
        total += cost
        lines.append(f"{experiment:<12} {len(mine):>5} {len(mine) - len(left):>5} {cost / 3600:>26.2f}")
    lines.append(f"about {_duration(total / workers)} left on {workers} workers (a rough model: STEPS_PER_S)")
    return "\n".join(lines)


def reproduce(budget: str, out: str | None = None, backend: str = "local", address: str | None = None,
              workers: int | None = None, quiet: bool = False, report_only: bool = False, dry_run: bool = False,
              echo: Callable[[str], None] = print, only: list[str] | None = None,
              beside: str | None = None) -> int:
    """The ``hppo-uav reproduce`` command: run the budget's grid into ``out`` (resumable), then write
    the report. Returns the exit code: 0, or 1 when a run failed (the report is written all the same)."""
    if budget not in GRID_BUDGETS:
        raise UserError(f"--budget {budget!r}: must be one of {', '.join(GRID_BUDGETS)}")
    out_text = out if out is not None else f"results/{budget}"
    out_dir = Path(out_text)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"--out {out_dir}: exists and is not a folder")
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    if n_workers < 1:
        raise UserError(f"--workers must be >= 1, got {n_workers}")
    if address is not None and backend != "ray":
        raise UserError("--address needs --backend ray")
    known = (*EVAL_ALGOS, *TABLE_ALGOS)
    for name in only or ():
        if name not in known:
            raise UserError(f"--only {name!r}: must be among {', '.join(known)}")
    if beside is not None and not Path(beside).is_dir():
        raise UserError(f"--beside {beside}: no such folder (expected another grid's results)")
    command = command_line(budget, out_text, backend, address, workers) + (f" --beside {beside}" if beside else "")
    if dry_run:
        echo(plan(budget, out_dir, n_workers))
        return 0
    t0 = time.perf_counter()
    outcomes: list[dict[str, Any]] = []
    if report_only and not out_dir.is_dir():
        raise UserError(f"--out {out_dir}: no such folder (nothing to report)")
    engine = None if report_only else open_backend(backend, n_workers, address)  # a missing Ray fails here
    try:
        with hold(out_dir, "--out"):  # one reproduce per output folder; each run also holds its own folder
            if engine is not None:
                jobs = [j for j in grid(budget, out_dir.resolve()) if not only or j["algo"] in only]
                outcomes = run_jobs(jobs, engine, quiet=quiet, workers=n_workers)
            files = report(budget, out_dir, command + (" --report" if report_only else ""), backend, n_workers,
                           time.perf_counter() - t0, beside)
    finally:
        if engine is not None:
            engine.close()
    bad = [o for o in outcomes if o["error"] and not o["error"].startswith("diverged")]
    n = len(outcomes)
    echo(f"{n} run{'s' * (n != 1)} made now; wrote {len(files)} files to {out_dir}, see {out_dir / 'REPORT.md'}")
    for o in bad:
        echo(f"failed: {o['name']}: {o['error']} (it runs again next time)")
    return 1 if bad else 0
