"""Many ``hppo-uav evaluate ... --json`` records in one process, so that torch and the package are
imported once instead of once per flight (a one-flight record on a fixed map takes a few
milliseconds to fly and seconds to start).

Each line of the standard input is ``DEST ARG ...``: the arguments of one ``hppo-uav evaluate``
(``--json`` is added) and the file its JSON goes to. A DEST that exists is skipped, so a stopped
batch resumes; each record is written to ``DEST.part`` and renamed when complete; each folder gets a
``COMMIT`` file with the commit that flew its first record. The flights are those of separate
``hppo-uav evaluate`` calls: every evaluation seeds its own scenarios and loads its own policy.

    printf '%s\\n' "out/planner/crossing.json --algo planner --scenario scenarios/crossing.yaml --episodes 1" \\
      | python scripts/evaluate_many.py
"""

from __future__ import annotations

import contextlib
import io
import shlex
import subprocess
import sys
from pathlib import Path

from rich.console import Console
from rich.progress import track

from hppo_uav.cli import main as hppo_uav

ROOT = Path(__file__).resolve().parent.parent


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run(lines: list[str]) -> int:
    jobs = []
    for number, line in enumerate(lines, 1):
        words = shlex.split(line)
        if not words:
            continue
        if len(words) < 2:
            print(f"evaluate_many: line {number}: expected DEST ARG ..., got {line.strip()!r}", file=sys.stderr)
            return 2
        dest = Path(words[0])
        if not (dest.is_file() and dest.stat().st_size > 0):
            jobs.append((dest, words[1:]))
    commit = _commit()
    for dest, args in track(jobs, description=f"{len(jobs)} records", console=Console(stderr=True),
                            disable=not jobs):
        dest.parent.mkdir(parents=True, exist_ok=True)
        stamp = dest.parent / "COMMIT"
        if not (stamp.is_file() and stamp.stat().st_size > 0):
            stamp.write_text(commit + "\n")
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = hppo_uav(["evaluate", *args, "--json"])
        if code != 0:
            print(f"evaluate_many: hppo-uav evaluate {shlex.join(args)}: exit code {code}", file=sys.stderr)
            return code
        part = dest.with_name(dest.name + ".part")
        part.write_text(out.getvalue())
        part.replace(dest)
    return 0


if __name__ == "__main__":
    sys.exit(run(sys.stdin.readlines()))
