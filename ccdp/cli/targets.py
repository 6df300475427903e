"""Where every command checks what it will write, before any work starts.

A command names its outputs (a run, a dataset or a reproduction folder; a results JSON, a PNG or an MP4) and
its inputs (the recipe, ``--demos``, the run it reads). :func:`check_folder` and :func:`check_file` resolve each
output and refuse it, with one :class:`~ccdp.errors.OutputError` that names the flag and the path, when:

- it is a dangling link or a link loop, or lies inside a file;
- it is of the wrong kind (a file where a folder is written, a folder where a file is, a suffix the writer
  does not make);
- it holds something and ``--overwrite`` was not given; or it holds something ccdp did not write, or of
  another kind (``--overwrite`` replaces only a run, a dataset, a reproduction or one file of the kind asked
  for: never a user's folder);
- what ``--overwrite`` would remove holds one of the command's inputs, or the current folder;
- it lies inside an input, or is one of a run's own files;
- nothing can be created where it goes (tried, not guessed: ``os.access`` says yes to root on an immutable
  folder).

:func:`check_distinct` refuses two outputs of one command that are the same path or nested.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from ccdp.errors import OutputError
from ccdp.util.files import probe_writable

KINDS = {"run": "a run", "dataset": "a dataset", "reproduction": "a reproduction"}


# ------------------------------------------------------------------ what a path is
def recognize(path: Path) -> str | None:
    """The kind of ccdp folder ``path`` is (``run``, ``dataset``, ``reproduction``), or None."""
    from ccdp.demos.dataset import is_dataset
    from ccdp.reproduce.jobs import is_reproduction
    from ccdp.runs.directory import is_run

    for kind, test in (("run", is_run), ("dataset", is_dataset), ("reproduction", is_reproduction)):
        if test(path):
            return kind
    return None


def describe(path: Path) -> str:
    """What ``path`` is, in words: ``a run``, ``a file``, ``a folder of 8 files that ccdp did not write (a.yaml, …)``."""
    if not path.exists():
        return "nothing"
    if not path.is_dir():
        return "a file"
    kind = recognize(path)
    if kind is not None:
        return KINDS[kind]
    entries = sorted(p.name for p in path.iterdir())
    if not entries:
        return "an empty folder"
    shown = ", ".join(entries[:3]) + (", …" if len(entries) > 3 else "")
    files = sum(1 for name in entries if not (path / name).is_dir())
    what = (f"{len(entries)} files" if files == len(entries) else
            f"{len(entries)} entries" if files else f"{len(entries)} folders")
    return f"a folder of {what} that ccdp did not write ({shown})"


def resolve(path: str | os.PathLike, flag: str) -> Path:
    """``path`` made absolute with its links followed; a dangling link, a loop or a path inside a file refused."""
    given = Path(path)
    if str(path) == "":
        raise OutputError(f"{flag}: an empty path")
    try:
        resolved = given.resolve()
        if os.path.islink(given):
            os.stat(given)
    except RuntimeError:  # Python < 3.13: a loop
        raise OutputError(f"{flag} {given}: is a loop of symbolic links") from None
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise OutputError(f"{flag} {given}: is a loop of symbolic links") from None
        if err.errno == errno.ENOENT:
            raise OutputError(f"{flag} {given}: is a link to {os.readlink(given)}, which does not exist") from None
        raise OutputError(f"{flag} {given}: cannot be read ({os.strerror(err.errno)})") from None
    ancestor = _existing_ancestor(resolved)
    if ancestor != resolved and not ancestor.is_dir():
        raise OutputError(f"{flag} {given}: lies inside the file {ancestor}")
    return resolved


def _existing_ancestor(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def _check_inputs(resolved: Path, given: Path, flag: str, inputs: Mapping[str, Path], *, removes: bool) -> None:
    for name, path in inputs.items():
        if path is None:
            continue
        source = Path(path).resolve()
        if _within(resolved, source) and (source.is_dir() or resolved == source):
            raise OutputError(f"{flag} {given}: lies inside {name} {path}, an input of this command; write elsewhere")
        if removes and _within(source, resolved):
            raise OutputError(f"{flag} {given}: holds {name} {path}, an input of this command, which --overwrite "
                              "would delete; write the new output elsewhere")


def _check_run_own(resolved: Path, given: Path, flag: str) -> None:
    """Refuse one of a run's own files (or a path under one): RUN/results.json or a new file is fine."""
    from ccdp.runs.directory import RUN_OWN, is_run

    for parent in resolved.parents:
        if is_run(parent):
            entry = resolved.relative_to(parent).parts[0]
            if entry in RUN_OWN:
                raise OutputError(f"{flag} {given}: is the run {parent}'s own {entry!r}; write elsewhere "
                                  "(its results.json or a new file)")
            return


# ------------------------------------------------------------------ the checks
def check_folder(path: str | os.PathLike, flag: str, kind: str, *, overwrite: bool = False, resume: bool = False,
                 inputs: Mapping[str, Path] | None = None, allow: Sequence[str] = (),
                 hint: str = "") -> bool:
    """Check the folder output ``path`` of ``kind`` (``run`` | ``dataset`` | ``reproduction``) before any work;
    returns whether it holds something (entries beyond ``allow``, e.g. a run holding only ``demos/``).

    ``resume``: the command continues what the folder holds (written into, not replaced)."""
    given, inputs = Path(path), dict(inputs or {})
    resolved = resolve(path, flag)
    if resolved.exists() and not resolved.is_dir():
        raise OutputError(f"{flag} {given}: is a file; {KINDS[kind]} is a folder: choose a new or empty folder")
    _check_run_own(resolved, given, flag)
    entries = [p.name for p in resolved.iterdir()] if resolved.exists() else []
    holds = bool(set(entries) - set(allow))
    if holds:
        found = recognize(resolved)
        if found != kind:
            raise OutputError(f"{flag} {given}: is {describe(resolved)}; ccdp writes {KINDS[kind]} only into a new "
                              f"or empty folder or over {KINDS[kind]}: choose another {flag}")
        if not (overwrite or resume):
            raise OutputError(f"{flag} {given}: already holds {KINDS[kind]}; pass --overwrite to replace it"
                              f"{hint} (or choose another {flag})")
    removes = holds and overwrite
    replaced = removes or kind == "dataset" and resolved.exists()  # a dataset is always written whole, then renamed
    if replaced and _within(Path.cwd().resolve(), resolved):
        raise OutputError(f"{flag} {given}: is the current folder or holds it, which cannot be replaced while in "
                          "use; run the command from another folder")
    _check_inputs(resolved, given, flag, inputs, removes=removes)
    _probe(resolved, given, flag, replaced=replaced)
    return holds


def check_file(path: str | os.PathLike, flag: str, suffixes: Sequence[str], *, overwrite: bool = False,
               inputs: Mapping[str, Path] | None = None, overwrite_flag: str = "--overwrite") -> Path:
    """Check the file output ``path`` (one of ``suffixes``, e.g. ``(".json",)``) before any work; returns it
    resolved."""
    given = Path(path)
    resolved = resolve(path, flag)
    names = " or ".join(f"FILE{s}" for s in suffixes)
    if resolved.is_dir():
        raise OutputError(f"{flag} {given}: is a folder; give a {names}")
    if resolved.suffix.lower() not in suffixes:
        raise OutputError(f"{flag} {given}: must name a {names} (the formats it writes: "
                          f"{', '.join(s.lstrip('.') for s in suffixes)})")
    _check_run_own(resolved, given, flag)
    _check_inputs(resolved, given, flag, dict(inputs or {}), removes=False)
    if resolved.exists() and not overwrite:
        raise OutputError(f"{flag} {given}: already exists; pass {overwrite_flag} to replace it (or choose another "
                          "file)")
    _probe(resolved.parent, given, flag, replaced=False)
    return resolved


def check_distinct(outputs: Mapping[str, Path | None]) -> None:
    """Refuse two outputs of one command that are the same path, or one inside the other."""
    seen: list[tuple[str, Path]] = []
    for flag, path in outputs.items():
        if path is None:
            continue
        resolved = Path(path).resolve()
        for other_flag, other in seen:
            if _within(resolved, other) or _within(other, resolved):
                raise OutputError(f"{flag} {path}: is also where {other_flag} writes; give each output its own "
                                  "path")
        seen.append((flag, resolved))


def _probe(resolved: Path, given: Path, flag: str, *, replaced: bool) -> None:
    """Try to create a file where the output goes: in the folder (written into), or beside it (replaced whole,
    or created with its missing parents)."""
    places = [resolved] if resolved.is_dir() else []
    if replaced or not resolved.exists():
        places.append(_existing_ancestor(resolved.parent))
    for place in places:
        try:
            probe_writable(place)
        except OutputError as err:
            raise OutputError(f"{flag} {given}: {err}") from None
