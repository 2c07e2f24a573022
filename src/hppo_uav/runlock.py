"""One writer per folder: an exclusive ``flock`` on ``FOLDER/hppo-uav.lock`` for the life of a run.

``train`` holds its run folder, ``evaluate`` a run folder it draws into, ``reproduce`` its output
folder and each of its run folders. A second writer is refused at once with a one-line
:class:`~hppo_uav.errors.UserError` naming the holder (its pid and command line, written in the
lock file). The kernel drops the lock when its holder exits in any way, ``kill -9`` included, so a
lock left by a dead process never blocks anyone; the holder removes the file when it is done.

The folder is created when the lock is taken (nothing is written before), and removed again, with
any parents created for it, if the command leaves nothing in it (a refused command writes nothing).
POSIX only (``fcntl``).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from hppo_uav.errors import UserError

LOCK_NAME = "hppo-uav.lock"


def holder_of(folder: str | os.PathLike[str]) -> str | None:
    """Who holds the folder's lock ("pid N: command"), or None when nobody does."""
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _read(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 1000).decode(errors="replace").strip()
    return text.splitlines()[0] if text else "pid unknown"


def _command() -> str:
    argv = [Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python", *sys.argv[1:]]
    if argv[0] == "__main__.py":
        argv[0] = "hppo-uav"
    text = " ".join(argv)
    return text if len(text) <= 300 else text[:297] + "..."


def _first_missing(folder: Path) -> Path | None:
    """The topmost of folder and its parents that does not exist yet (None: folder exists)."""
    missing = None
    for p in (folder, *folder.parents):
        if p.exists():
            break
        missing = p
    return missing


def _remove_empty(folder: Path, created: Path | None) -> None:
    if created is None:
        return
    p = folder
    while True:
        try:
            p.rmdir()
        except OSError:  # not empty (or gone): keep it and everything above
            return
        if p == created or p.parent == p:
            return
        p = p.parent


def _acquire(path: Path, flag: str, folder: Path, what: str | None) -> int:
    for _ in range(20):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise UserError(f"{flag} {folder}: cannot write in this folder ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read(fd)
            os.close(fd)
            raise UserError(f"{flag} {folder}: in use by another hppo-uav process ({holder}); wait for it "
                            "to finish or use another folder") from None
        # Its last holder may have removed the file between our open and our lock: lock the new one.
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"pid {os.getpid()}: {what or _command()}\n".encode())
            return fd
        os.close(fd)
    raise UserError(f"{flag} {folder}: its lock file keeps changing; is another process using it?")


@contextlib.contextmanager
def hold(folder: str | os.PathLike[str], flag: str = "--out", what: str | None = None) -> Iterator[Path]:
    """Hold ``folder`` (created if needed) for the block; ``flag`` and ``what`` word the messages."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{flag} {folder}: exists and is not a folder")
    created = _first_missing(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{flag} {folder}: cannot create folder ({exc.strerror})") from None
    path = folder / LOCK_NAME
    try:
        fd = _acquire(path, flag, folder, what)
    except BaseException:
        _remove_empty(folder, created)
        raise
    try:
        yield folder
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)
        _remove_empty(folder, created)
