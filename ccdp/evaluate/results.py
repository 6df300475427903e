"""The one reader of results JSONs (written by ``ccdp eval``, ``ccdp run`` and ``ccdp reproduce``): every file a
command reads back (the paired comparison, the reproduction's report, a reproduction that resumes) passes
:func:`read_results`, which checks its shape and refuses a damaged file with a :class:`ResultsError` naming it."""

from __future__ import annotations

import json
import math
import os

from ccdp.errors import CCDPError

#: what every results JSON holds
TEXT_KEYS = ("task", "method", "split")
COUNT_KEYS = ("episodes", "max_attempts")
PER_EPISODE = ("attempts", "successes")
#: rates that are a number in [0, 1], or null where they do not apply
RATE_KEYS = ("success_rate", "implicit_objective_rate", "repeat_failure_rate")
REQUIRED = (*TEXT_KEYS, *COUNT_KEYS, "scenarios", *PER_EPISODE, "success_rate")
WHAT = "not a results JSON of ccdp eval or ccdp run"


class ResultsError(CCDPError):
    """A results file that is missing, unreadable or of the wrong shape."""


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a results JSON holds")


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_results(path: str | os.PathLike) -> dict:
    """The results dict of ``path``, checked: the keys of :data:`REQUIRED`, one attempt count and one success per
    episode, finite numbers (NaN and Infinity are refused); a :class:`ResultsError` naming the file otherwise."""
    try:
        with open(path, encoding="utf-8") as f:
            result = json.load(f, parse_constant=_no_constant)
    except (OSError, UnicodeDecodeError) as err:
        raise ResultsError(f"{path}: cannot read it ({getattr(err, 'strerror', None) or err})") from None
    except ValueError as err:
        raise ResultsError(f"{path}: damaged JSON ({err}); {WHAT}") from None
    check_results(result, path)
    return result


def check_results(result, path) -> None:
    """Refuse (:class:`ResultsError` naming ``path`` and the key) a results dict of the wrong shape."""
    if not isinstance(result, dict):
        raise ResultsError(f"{path}: holds a JSON {type(result).__name__}, {WHAT}")
    missing = [k for k in REQUIRED if k not in result]
    if missing:
        raise ResultsError(f"{path}: {missing[0]}: missing ({WHAT})")
    for key in TEXT_KEYS:
        if not isinstance(result[key], str) or not result[key]:
            raise ResultsError(f"{path}: {key}: must be a name, got {result[key]!r}")
    for key in COUNT_KEYS:
        value = result[key]
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ResultsError(f"{path}: {key}: must be a whole number >= 1, got {value!r}")
    episodes = result["episodes"]
    for key, fits, what in (("attempts", _number, "numbers"),
                            ("successes", lambda v: isinstance(v, bool) or v in (0, 1), "true/false values")):
        values = result[key]
        if not isinstance(values, list) or not all(fits(v) for v in values):
            raise ResultsError(f"{path}: {key}: must be a list of {what}, one per episode")
        if len(values) != episodes:
            raise ResultsError(f"{path}: {key}: {len(values)} entries for {episodes} episodes")
    for key in RATE_KEYS:
        value = result.get(key)
        if value is None and key != "success_rate":
            continue
        if not _number(value) or not 0 <= value <= 1:
            raise ResultsError(f"{path}: {key}: must be a number in [0, 1], got {value!r}")
    value = result.get("mean_attempts")
    if value is not None and not _number(value):
        raise ResultsError(f"{path}: mean_attempts: must be a finite number, got {value!r}")
