"""The runner: the unfinished jobs of a grid handed to a pool of local processes or to Ray tasks,
with a progress display. Both backends call ``targets.run_one`` on the same job (sent across as
``Job.to_dict()``), so a grid gives the same results on either. Each finished run writes
``OUT/runs/NAME/eval.json`` at once; a finished run is never started again, so a kill loses at most
the runs in flight (and those resume from their checkpoints)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hppo_uav.errors import UserError
from hppo_uav.experiments.grid import duration, estimate_s, finished, unique_runs
from hppo_uav.experiments.job import Job
from hppo_uav.experiments.targets import (
    run_one,
)
from hppo_uav.files import write_atomic


def work(job: Job | dict[str, Any]) -> dict[str, Any]:
    """Run one job in a worker (either backend): the result, or why it failed. A diverged training
    (NonFiniteError: deterministic, a rerun diverges again) is recorded in failed.json and counts as
    finished; any other error is reported and the run is tried again next time."""
    from hppo_uav.learners.ppo import NonFiniteError

    if isinstance(job, dict):  # sent across a process or Ray boundary as Job.to_dict()
        job = Job.from_dict(job)
    t0 = time.perf_counter()
    outcome: dict[str, Any] = {"dir": job.dir, "name": job.name, "result": None, "error": None}
    try:
        outcome["result"] = run_one(job)
    except NonFiniteError as exc:
        outcome["error"] = f"diverged: {exc}"
        values = job.to_dict()
        record = {k: values[k] for k in ("algo", "scenario", "seed", "budget", "steps", "set", "tag")}
        write_atomic(Path(job.dir) / "failed.json",
                      (json.dumps({**record, "error": str(exc), "kind": "diverged"}, indent=1) + "\n").encode())
    except Exception as exc:  # one run's failure must not stop the grid
        outcome["error"] = f"{type(exc).__name__}: {exc}"
    outcome["wall_s"] = time.perf_counter() - t0
    return outcome


RUN_FILES = ("eval.json", "failed.json", "config.json", "metrics.csv", "policy.json", "policy.safetensors")
"""What the report reads from a run folder; a Ray task sends these back, for clusters without a
shared file system."""


def _ray_work(payload: dict[str, Any]) -> dict[str, Any]:
    outcome = work(payload)
    folder = Path(outcome["dir"])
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

    def imap(self, jobs: list[Job]) -> Iterator[dict[str, Any]]:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(self.workers, len(jobs)), initializer=exit_with_parent,
                                          initargs=(os.getpid(),)) as pool:
            yield from pool.imap_unordered(work, [job.to_dict() for job in jobs])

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

    def imap(self, jobs: list[Job]) -> Iterator[dict[str, Any]]:
        task = self.ray.remote(num_cpus=1)(_ray_work)
        refs = [task.remote(job.to_dict()) for job in jobs]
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

    def __init__(self, todo: list[Job], done: int, workers: int, quiet: bool) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.left = {job.dir: estimate_s(job) for job in todo}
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
        return f"{to_go} to go, {running} running, about {duration(eta)} left"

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


def run_jobs(jobs: list[Job], backend: LocalBackend | RayBackend, quiet: bool = True,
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
