"""Files that appear whole or not at all, and errors that name them.

Every file the project writes (checkpoints, policies, records, reports, pictures, scenario files)
goes through :func:`atomic_path`: the content is written to a temporary file in the same folder,
flushed to disk, then renamed over the target. A kill, a full disk or an unwritable folder leaves
the previous file as it was and no temporary file behind (a ``kill -9`` may leave one, which the
next writer of that file removes); the OSError raised names the file the user asked for, never the
temporary one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _temp_prefix(final: Path) -> str:
    return f".{final.name}."


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends without error it replaces ``path``."""
    final = Path(path)
    tmp: Path | None = None
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        for stale in final.parent.glob(f"{_temp_prefix(final)}*.tmp"):  # left by a killed writer
            stale.unlink(missing_ok=True)
        fd, name = tempfile.mkstemp(dir=final.parent, prefix=_temp_prefix(final), suffix=".tmp")
        os.close(fd)
        tmp = Path(name)
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        mode = final.stat().st_mode & 0o777 if final.exists() else 0o644
        os.chmod(tmp, mode)
        os.replace(tmp, final)
        tmp = None
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(final)) from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()


def write_atomic(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` whole or not at all."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)
