"""Files written atomically (a temporary sibling renamed over the target), checkpoints loaded safely
(``weights_only=True``), and the one place where a failing writer becomes an :class:`~ccdp.errors.OutputError`
naming the path (:func:`writing`)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path

import torch

from ccdp.errors import CheckpointError, OutputError

CHECKPOINT_FORMAT = 1  # the layout of a ccdp checkpoint file; safe_load refuses another


def reason(err: BaseException) -> str:
    """A writer's failure in a few words (``Permission denied``, ``Read-only file system``, ...)."""
    if isinstance(err, BrokenPipeError):
        return "the encoder stopped (its output cannot be written)"
    if isinstance(err, OSError) and err.errno is not None:
        return os.strerror(err.errno)
    return str(err) or type(err).__name__


@contextlib.contextmanager
def writing(path: str | Path):
    """Turn any failure of the writing inside (an ``OSError`` of Python, ffmpeg or matplotlib; a broken pipe to
    an encoder) into one :class:`OutputError` that names ``path``."""
    try:
        yield
    except OutputError:
        raise
    except OSError as err:
        raise OutputError(f"{path}: cannot write it ({reason(err)})") from None


def probe_writable(folder: str | Path) -> None:
    """Refuse (:class:`OutputError`) a folder in which no file can be created, before any work: a file is
    created and removed there (``os.access`` says yes to root on an immutable folder, which then refuses)."""
    folder = Path(folder)
    try:
        fd, tmp = tempfile.mkstemp(prefix=".ccdp-probe-", dir=folder)
    except OSError as err:
        code = err.errno
        why = "it is not a folder" if code == errno.ENOTDIR else reason(err)
        raise OutputError(f"{folder}: cannot write in it ({why})") from None
    os.close(fd)
    os.unlink(tmp)


def atomic_write(path: str | Path, write) -> Path:
    """``write(tmp_path)`` into a temporary file beside ``path``, then rename: never a half-written file. A
    failure to write is an :class:`OutputError` naming ``path``.

    The file gets mode 0644 (mkstemp's 0600 is for temporaries, not for results others read)."""
    path = Path(path)
    with writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
        os.close(fd)
        try:
            write(Path(tmp))
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return path


def write_json(obj: dict, path: str | Path) -> Path:
    """JSON, written atomically (:func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2) + "\n"))


def atomic_save(obj, path: Path) -> None:
    """torch.save, written atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: torch.save(obj, tmp))


def safe_load(path: Path) -> dict:
    """torch.load(weights_only=True) with a clear error for a missing or corrupt file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: missing checkpoint")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001  (any unpickling failure is a corrupt file)
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(err).__name__})") from None
    if not isinstance(obj, dict) or obj.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a ccdp checkpoint (format {CHECKPOINT_FORMAT})")
    return obj
