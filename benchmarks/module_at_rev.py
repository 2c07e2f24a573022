"""One module of the package as it was at an earlier commit, loaded beside today's (the rest of the
package stays today's): what the interleaved before/after benchmarks time against."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def module_at(rev: str, relpath: str, name: str):
    """``relpath`` (e.g. ``src/hppo_uav/learners/policy.py``) at ``rev`` (``git show``) as the module ``name``."""
    try:
        src = subprocess.run(["git", "show", f"{rev}:{relpath}"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        sys.exit(f"cannot read {relpath} at {rev!r}: {exc}")
    path = Path(tempfile.mkdtemp(prefix="bench-at-rev-")) / f"{name}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module
