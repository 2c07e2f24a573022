"""The grid's finished runs as the report reads them: each run's eval.json or failed.json, its
training curve, the statistics of a method on a preset (``cell``), the best run of a method, and
the CSV writer of the report's tables."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hppo_uav.experiments.grid import GRID_BUDGETS, Budget, grid, unique_runs
from hppo_uav.experiments.job import Job
from hppo_uav.experiments.targets import (
    cell_stats,
)
from hppo_uav.files import atomic_path
from hppo_uav.stats import mean_ci95


def _load(job: Job) -> dict[str, Any] | None:
    path = Path(job.dir) / "eval.json"
    if not path.is_file():
        return None
    r = json.loads(path.read_text())
    return r if "per_episode" in r else None


def _failed(job: Job) -> dict[str, Any] | None:
    path = Path(job.dir) / "failed.json"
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
    return c


@dataclass
class Collected:
    """The grid's results, grouped as the report needs them."""

    budget: Budget
    jobs: list[Job]
    results: dict[str, dict[str, Any]]
    """Run folder -> eval.json."""
    failed: dict[str, dict[str, Any]]
    """Run folder -> failed.json (diverged runs)."""

    def of(self, experiment: str, **match: Any) -> tuple[list[dict[str, Any]], list[str], int]:
        """Results, folders and failed count of the jobs of one experiment that match."""
        jobs = [j for j in self.jobs
                if j.experiment == experiment and all(getattr(j, k) == v for k, v in match.items())]
        done = [j for j in jobs if j.dir in self.results]
        return ([self.results[j.dir] for j in done], [j.dir for j in done],
                sum(j.dir in self.failed for j in jobs))

    @property
    def missing(self) -> list[str]:
        return [j.name for j in unique_runs(self.jobs)
                if j.dir not in self.results and j.dir not in self.failed]


def collect(budget: str, out: str | Path) -> Collected:
    jobs = grid(budget, Path(out).resolve())
    results, failed = {}, {}
    for job in unique_runs(jobs):
        r = _load(job)
        if r is not None:
            results[job.dir] = r
        elif (f := _failed(job)) is not None:
            failed[job.dir] = f
    return Collected(GRID_BUDGETS[budget], jobs, results, failed)


def fmt_number(x: float, digits: int = 1) -> str:
    return "" if x is None or x != x else f"{x:,.{digits}f}"


def write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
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


def best_run(c: Collected, algo: str, scenario: str) -> tuple[dict[str, Any], str, int] | None:
    """The best finished run of a method on a preset by test success (ties: the lowest seed): its
    eval.json, its folder and how many runs it was chosen from; None if none finished."""
    rs, folders, _ = c.of("tables", algo=algo, scenario=scenario)
    if not rs:
        return None
    best = max(range(len(rs)), key=lambda j: (rs[j]["success_rate"], -rs[j]["seed"]))
    return rs[best], folders[best], len(rs)


def shown_episode(c: Collected, scenario: str) -> int:
    """The test episode of Figs. 13-14 and the replays: the first that the best H-PPO run arrives in."""
    best = best_run(c, "hppo", scenario)
    events = best[0]["per_episode"]["event"] if best else []
    return events.index("arrival") if "arrival" in events else 0
