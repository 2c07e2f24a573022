"""The paper's experiments (section 5) as one command: train, test, tabulate and draw.

    hppo-uav reproduce --budget smoke|paper|long --out results/paper [--backend local|ray] [--address HOST:PORT]

The package, read in this order: ``job`` (a run as a frozen record), ``grid`` (the budgets and the
jobs), ``runner`` (the local and Ray backends and the progress display), ``results`` (reading the
finished runs), ``figures`` and ``robustness_section`` (the report's figures and CSV files),
``report`` (the tables and REPORT.md), ``paper`` (the paper's published numbers); this module is
the command. ``targets`` runs one job (train, test) and tabulates grids of its own.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hppo_uav.errors import UserError
from hppo_uav.experiments.grid import GRID_BUDGETS, TABLE_ALGOS, duration, estimate_s, finished, grid
from hppo_uav.experiments.report import report
from hppo_uav.experiments.runner import open_backend, run_jobs
from hppo_uav.experiments.targets import (
    EVAL_ALGOS,
)
from hppo_uav.runlock import hold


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
        mine = [j for j in jobs if j.experiment == experiment and j.dir not in seen]
        seen.update(j.dir for j in mine)
        left = [j for j in mine if not finished(j)]
        cost = sum(estimate_s(j) for j in left)
        total += cost
        lines.append(f"{experiment:<12} {len(mine):>5} {len(mine) - len(left):>5} {cost / 3600:>26.2f}")
    lines.append(f"about {duration(total / workers)} left on {workers} workers (a rough model: STEPS_PER_S)")
    return "\n".join(lines)


def reproduce(budget: str, out: str | None = None, backend: str = "local", address: str | None = None,
              workers: int | None = None, quiet: bool = False, report_only: bool = False, dry_run: bool = False,
              echo: Callable[[str], None] = print, only: list[str] | None = None,
              beside: str | list[str] | None = None) -> int:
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
    besides = [beside] if isinstance(beside, str) else list(beside or ())
    for other in besides:
        if not Path(other).is_dir():
            raise UserError(f"--beside {other}: no such folder (expected another grid's results)")
    command = command_line(budget, out_text, backend, address, workers) + "".join(f" --beside {b}" for b in besides)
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
                jobs = [j for j in grid(budget, out_dir.resolve()) if not only or j.algo in only]
                outcomes = run_jobs(jobs, engine, quiet=quiet, workers=n_workers)
            files = report(budget, out_dir, command + (" --report" if report_only else ""), backend, n_workers,
                           time.perf_counter() - t0, besides)
    finally:
        if engine is not None:
            engine.close()
    bad = [o for o in outcomes if o["error"] and not o["error"].startswith("diverged")]
    n = len(outcomes)
    echo(f"{n} run{'s' * (n != 1)} made now; wrote {len(files)} files to {out_dir}, see {out_dir / 'REPORT.md'}")
    for o in bad:
        echo(f"failed: {o['name']}: {o['error']} (it runs again next time)")
    return 1 if bad else 0
