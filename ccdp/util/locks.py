"""One writer per output: an exclusive ``fcntl`` lock beside the folder a command writes, so that a second
command writing the same run, dataset or reproduction at the same time is refused instead of mixing its
files with the first one's.

The lock is a hidden sibling file ``.NAME.lock`` (the folder itself is renamed when a run is replaced whole,
so it cannot hold its own lock); it is removed on release, and a lock file that a releasing holder removed
between our ``open`` and our ``flock`` is detected (its inode is no longer the path's) and taken again.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

from ccdp.errors import OutputError


def lock_path(target: Path) -> Path:
    target = Path(target).resolve()
    return target.parent / f".{target.name}.lock"


@contextlib.contextmanager
def exclusive(target: str | Path, flag: str = "--out"):
    """Hold the lock of ``target`` for the block; :class:`OutputError` at once if another process holds it."""
    path = lock_path(Path(target))
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise OutputError(f"{flag} {target}: another ccdp command (pid {holder}) is writing it now; wait for "
                              f"it to end or choose another {flag}") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # released and removed while we waited: take the new one
    try:
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.close(fd)
