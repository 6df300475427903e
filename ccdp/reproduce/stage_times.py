"""Wall and CPU seconds of every stage of a reproduction, kept in ``OUT/timings.json``, and their table.

The task processes of one reproduction (``--jobs``) share the file: each stage's entry is merged in under an
exclusive lock (``flock``) and the file is rewritten atomically.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import time
from pathlib import Path

from ccdp.errors import CCDPError
from ccdp.util.files import write_json

STAGES = ("demos", "train", "eval", "video")
TIMES = ("wall_s", "cpu_s")


class TimingsError(CCDPError):
    """A ``timings.json`` that is not what a reproduction writes (it is left as it is)."""


def read_timings(path: Path) -> dict:
    """The stage times stored in ``path``: {what: {stage: {wall_s: s, cpu_s: s}}}; {} when there is no file.

    A file that is not valid JSON of that shape raises :class:`TimingsError` naming it and what is wrong."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as error:
        raise TimingsError(f"{path}: cannot read the stage times ({type(error).__name__}); remove or fix the file") \
            from None
    try:
        stored = json.loads(text)
    except ValueError as error:
        raise TimingsError(f"{path}: not valid JSON ({error.msg}, line {error.lineno}); remove or fix the file") \
            from None

    def bad(where: str, what: str) -> TimingsError:
        return TimingsError(f"{path}: {where}: {what}; remove or fix the file")

    if not isinstance(stored, dict):
        raise bad("top level", f"must be an object {{task or run: {{stage: times}}}}, got {_kind(stored)}")
    for what, stages in stored.items():
        if not isinstance(stages, dict):
            raise bad(what, f"must be an object {{stage: times}}, got {_kind(stages)}")
        for stage, entry in stages.items():
            if stage not in STAGES:
                raise bad(f"{what}.{stage}", f"unknown stage (known: {', '.join(STAGES)})")
            if not isinstance(entry, dict) or set(entry) != set(TIMES):
                raise bad(f"{what}.{stage}", f"must be an object with {' and '.join(TIMES)}, got {_kind(entry)}")
            for key, value in entry.items():
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                        or value < 0:
                    raise bad(f"{what}.{stage}.{key}", f"must be a number of seconds >= 0, got {_kind(value)}")
    return stored


def _kind(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else f"{type(value).__name__} {text[:37]}..."


class StageTimes:
    """Wall and CPU seconds of every stage, kept in ``OUT/timings.json`` (written atomically after each)."""

    def __init__(self, out: Path):
        self.path = Path(out) / "timings.json"
        self.stored = read_timings(self.path)
        self.now: list[tuple[str, str, str]] = []  # (what, stage, "done" | "reused") in this invocation

    def run(self, what: str, stage: str, work):
        wall, cpu = time.perf_counter(), time.process_time()
        value = work()
        entry = {"wall_s": round(time.perf_counter() - wall, 2), "cpu_s": round(time.process_time() - cpu, 2)}
        with locked(self.path):  # a reproduction's task processes (--jobs) share the file: merge, then write
            self.stored = read_timings(self.path) or self.stored
            self.stored.setdefault(what, {})[stage] = entry
            write_json(self.stored, self.path)
        self.now.append((what, stage, "done"))
        return value

    def reused(self, what: str, stage: str) -> None:
        self.now.append((what, stage, "reused"))

    def table(self, elapsed: float | None = None, processes: int = 1) -> str:
        """Per task: demos, and per run train / eval / video (wall s; '·' = finished before this invocation);
        ``elapsed``: the invocation's own wall seconds, ``processes``: how many ran the stages side by side."""
        rows, sums, cpu = [], dict.fromkeys(STAGES, 0.0), 0.0
        for what in dict.fromkeys(w for w, _, _ in self.now):
            cells = []
            for stage in STAGES:
                status = next((s for w, st, s in self.now if w == what and st == stage), None)
                if status == "done":
                    sums[stage] += self.stored[what][stage]["wall_s"]
                    cpu += self.stored[what][stage]["cpu_s"]
                cells.append(f"{self.stored[what][stage]['wall_s']:.0f}" if status == "done" else
                             "·" if status == "reused" else "")
            rows.append(f"| {what} | " + " | ".join(cells) + " |")
        head = ["| stage times (wall s) | " + " | ".join(STAGES) + " |", "|---" * (len(STAGES) + 1) + "|"]
        total = "| total | " + " | ".join(f"{sums[s]:.0f}" for s in STAGES) + " |"
        if processes > 1:
            foot = (f"stages: wall {sum(sums.values()):.0f} s and CPU {cpu:.0f} s summed over {processes} processes "
                    f"side by side; the reproduction took {elapsed:.0f} s")
        else:
            foot = f"wall {sum(sums.values()):.0f} s, CPU {cpu:.0f} s (this process, all threads)"
        return "\n".join(head + rows + [total, "", foot]) + "\n"


@contextlib.contextmanager
def locked(path: Path):
    """An exclusive lock beside ``path`` (``flock``) for the read-merge-write of a file several processes share."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
