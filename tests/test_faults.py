"""Fault injection: kills at random points, kills inside a checkpoint write, a full disk, two
writers on one folder, a killed ``reproduce``. Nothing is lost and nothing half-written."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numba
import pytest
import torch

from hppo_uav.cli import main
from hppo_uav.learners.checkpoint import load_pair, save_pair
from hppo_uav.runlock import LOCK_NAME, holder_of

TINY = ["--set", "num_envs=8", "--set", "num_steps=32", "--set", "low.hidden=[32,32]", "--set",
        "high.hidden=[16,16]", "--set", "checkpoint_every=1", "--set", "torch_threads=1", "--quiet"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


@pytest.fixture(autouse=True)
def _restore_threads():
    """In-process runs set torch_threads=1 (exact resume needs the same threads as the killed run)."""
    before = torch.get_num_threads(), numba.get_num_threads()
    yield
    torch.set_num_threads(before[0])
    numba.set_num_threads(before[1])


def _train_cmd(algo: str, out: Path, steps: int, seed: int = 3) -> list[str]:
    return ["train", "--algo", algo, "--steps", str(steps), "--seed", str(seed), "--out", str(out), *TINY]


def _spawn(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hppo_uav", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float = 120) -> None:
    deadline = time.time() + timeout_s
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() < deadline, f"{path} never appeared"
        time.sleep(0.05)


@pytest.mark.parametrize("algo, steps, kills", [("ppo", 256 * 16, 2), ("hppo", 256 * 12, 2)])
def test_kill_9_at_random_points_then_resume_gives_the_same_policy(algo, steps, kills, tmp_path):
    """SIGKILL at seeded random moments after the first checkpoint (inside an iteration, a
    checkpoint write, the metrics): ``--resume`` ends with the bytes of the uninterrupted run."""
    assert main(_train_cmd(algo, tmp_path / "whole", steps)) == 0
    whole = (tmp_path / "whole" / "policy.safetensors").read_bytes()
    rng = random.Random(f"{algo}-kill")
    for k in range(kills):
        out = tmp_path / f"killed{k}"
        proc = _spawn(_train_cmd(algo, out, steps))
        _wait_for(out / "checkpoint.json", proc)
        time.sleep(rng.uniform(0.0, 1.2))
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
        assert holder_of(out) is None, "a killed holder leaves no lock that blocks"
        assert main(["train", "--resume", str(out), "--quiet"]) == 0
        assert (out / "policy.safetensors").read_bytes() == whole, f"kill {k} of {algo}: another policy"
        rows = (out / "metrics.csv").read_text().splitlines()[1:]
        iterations = json.loads((out / "checkpoint.json").read_text())["iteration"]
        assert len(rows) == iterations, "metrics.csv holds each iteration once"


KILLER = textwrap.dedent("""
    import os, signal, sys
    import torch
    from hppo_uav.learners import checkpoint

    base, stage = sys.argv[1], sys.argv[2]
    checkpoint.save_pair(base, {"w": torch.zeros(3)}, {"n": 1})  # the previous checkpoint

    def die(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGKILL)

    if stage == "tensors":  # half the tensor file written, then killed
        real = checkpoint.save_file
        def half(tensors, path):
            real(tensors, path)
            with open(path, "r+b") as f:
                f.truncate(40)
            die()
        checkpoint.save_file = half
    else:  # killed just before the n-th rename (1: the pending JSON, 2: the tensors, 3: the JSON)
        real_replace, calls = os.replace, [0]
        def replace(src, dst):
            calls[0] += 1
            if calls[0] == int(stage):
                die()
            real_replace(src, dst)
        os.replace = replace
    checkpoint.save_pair(base, {"w": torch.ones(4)}, {"n": 2})
""")


@pytest.mark.parametrize("stage, survivor", [("tensors", 1), ("1", 1), ("2", 1), ("3", 2)])
def test_kill_during_a_checkpoint_write_leaves_a_whole_pair(stage, survivor, tmp_path):
    base = tmp_path / "checkpoint"
    proc = subprocess.run([sys.executable, "-c", KILLER, str(base), stage], capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    tensors, meta = load_pair(base)  # never "does not match": the old pair, or the new one whole
    assert meta["n"] == survivor
    assert tensors["w"].shape == ((3,) if survivor == 1 else (4,))
    save_pair(base, {"w": torch.full((5,), 2.0)}, {"n": 3})  # the next write clears what the kill left
    assert load_pair(base)[1]["n"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.json", "checkpoint.safetensors"]


def _no_space(after: int, only: str = ""):
    """An os.fsync that reports a full disk from its ``after``-th call on (for files whose name
    holds ``only``)."""
    real, calls = os.fsync, [0]

    def fsync(fd):
        if only in os.path.basename(os.readlink(f"/proc/self/fd/{fd}")):
            calls[0] += 1
            if calls[0] > after:
                raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)

    return fsync


def _no_space_in_tensors(after: int):
    """A safetensors writer that writes half of the file, then finds the disk full, from its
    ``after``-th call on."""
    from hppo_uav.learners import checkpoint

    real, calls = checkpoint.save_file, [0]

    def save_file(tensors, path):
        calls[0] += 1
        real(tensors, path)
        if calls[0] > after:
            with open(path, "r+b") as f:
                f.truncate(os.path.getsize(path) // 2)
            raise OSError(errno.ENOSPC, "No space left on device")

    return checkpoint, "save_file", save_file


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="names an open file from /proc")
@pytest.mark.parametrize("where", ["fsync", "write"])
def test_disk_full_on_a_checkpoint_is_one_line_and_keeps_the_last_one(where, tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    if where == "fsync":
        monkeypatch.setattr(os, "fsync", _no_space(after=2, only="checkpoint"))  # the first checkpoint fits
    else:
        monkeypatch.setattr(*_no_space_in_tensors(after=1))
    assert main(_train_cmd("ppo", out, 256 * 4)) == 2
    err = capsys.readouterr().err
    assert err.strip() in (f"hppo-uav: error: {out / name}: No space left on device"
                           for name in ("checkpoint.json", "checkpoint.safetensors")), err
    monkeypatch.undo()
    assert load_pair(out / "checkpoint")[1]["iteration"] == 1
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") or p.suffix in (".tmp", ".pending")]
    assert main(["train", "--resume", str(out), "--quiet"]) == 0  # space again: it goes on


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="names an open file from /proc")
def test_disk_full_on_the_report_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    out = tmp_path / "results"
    out.mkdir()
    monkeypatch.setattr(os, "fsync", _no_space(after=0))
    assert main(["reproduce", "--budget", "smoke", "--out", str(out), "--report", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and str(out) in err and ".tmp" not in err
    assert [p for p in out.rglob("*") if p.is_file()] == [], "nothing half-written"


HOLDER = "import sys, time\nfrom hppo_uav.runlock import hold\nwith hold(sys.argv[1]):\n" \
         "    print('held', flush=True)\n    time.sleep(120)\n"


def test_a_second_writer_is_refused_until_the_first_dies(tmp_path, capsys):
    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(run)], stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "held"
        (run / "config.json").write_text("{}")  # a run folder, for evaluate
        for argv in (_train_cmd("ppo", run, 256),
                     ["evaluate", "--algo", "reactive", "--episodes", "1", "--png", str(run / "f.png")],
                     ["reproduce", "--budget", "smoke", "--out", str(run), "--report", "--quiet"]):
            assert main(argv) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and f"in use by another hppo-uav process (pid {holder.pid}:" in err, err
        assert sorted(p.name for p in run.iterdir()) == ["config.json", LOCK_NAME]
    finally:
        holder.kill()
        holder.wait()
    (run / "config.json").unlink()
    assert main(_train_cmd("ppo", run, 256)) == 0  # the dead holder's lock does not block
    assert not (run / LOCK_NAME).exists()


def test_two_trainings_started_on_one_folder(tmp_path):
    """The issue's race: two runs at once on one folder. One trains, the other is refused."""
    run = tmp_path / "D"
    procs = [_spawn(_train_cmd("ppo", run, 256 * 4, seed)) for seed in (1, 2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    loser = next(err for code, err in results if code == 2)
    # Refused while the other trains, or (if it started late) because the other has finished there.
    assert ("in use by another hppo-uav process" in loser or "holds a run already" in loser), loser
    assert loser.count("\n") == 1
    winner_seed = 1 + [code for code, _ in results].index(0)
    assert json.loads((run / "config.json").read_text())["seed"] == winner_seed
    assert json.loads((run / "policy.json").read_text())["config"]["seed"] == winner_seed
    iterations = [int(float(r["iteration"])) for r in _csv(run / "metrics.csv")]
    assert iterations == list(range(1, 5))


def _csv(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_tensorboard_of_a_resumed_run_keeps_every_iteration(tmp_path):
    import argparse

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from hppo_uav.cli.train import config_from_args
    from hppo_uav.learners.train import Interrupted, Trainer

    ns = argparse.Namespace(config=None, algo="ppo", scenario="paper-5", seed=0, steps=256 * 5,
                            set=[s for s in TINY if "=" in s])
    cfg = config_from_args(ns)
    out = tmp_path / "run"
    trainer = Trainer(cfg, out)

    def stop_after_two(step, row):
        if row["iteration"] == 2:
            trainer.stop_requested = True

    with pytest.raises(Interrupted):
        trainer.run(stop_after_two)
    Trainer(cfg, out, resume=True).run()
    events = EventAccumulator(str(out / "tb"))
    events.Reload()
    steps = [e.step for e in events.Scalars("charts/SPS")]
    assert steps == [256 * j for j in range(1, 6)], steps
    assert len(_csv(out / "metrics.csv")) == 5


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_reproduce_killed_with_sigkill_leaves_no_worker_running(tmp_path):
    """The planner's runs are the slow ones (about a second per episode): a worker left behind
    would go on for many seconds."""
    out = tmp_path / "results"
    proc = _spawn(["reproduce", "--budget", "smoke", "--out", str(out), "--only", "planner", "--workers", "1",
                   "--quiet"])
    deadline = time.time() + 180
    workers: list[int] = []
    while not workers:
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() < deadline, "no worker started"
        time.sleep(0.05)
        workers = [pid for pid in _children(proc.pid) if "spawn_main" in _cmdline(pid)]
    time.sleep(3.0)  # imported, and planning its first scenarios
    assert proc.poll() is None and all(_alive(pid) for pid in workers)
    proc.send_signal(signal.SIGKILL)
    t0 = time.time()
    proc.wait(timeout=60)  # not communicate(): a worker left running would hold the pipes open
    while any(_alive(pid) for pid in workers) and time.time() - t0 < 20:
        time.sleep(0.05)
    gone_after_s = time.time() - t0
    for pid in workers:  # whatever the outcome, leave nothing running
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert gone_after_s < 2.0, f"workers went on for {gone_after_s:.1f} s after the kill"
    assert all(holder_of(folder) is None for folder in (out / "runs").iterdir()) if (out / "runs").exists() else True


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text()
    except OSError:
        return ""
