"""One vocabulary of value checks (numbers, intervals, names, lists) for recipes and the command line.

A check takes ``(value, key)`` and returns the value, or raises :class:`~ccdp.errors.RecipeError` naming
``key`` — a recipe key path (``train.lr``) or a command-line flag (``--episodes``), so that both report
bad input the same way: one line, ``KEY: must be >= 1, got 0``.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Mapping
from typing import Any

from ccdp.errors import RecipeError

NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

# A check takes (value, key) and returns the value, or raises RecipeError naming the key.
Check = Callable[[Any, str], Any]


def _describe(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def integer(minimum: int | None = None, maximum: int | None = None, nullable: bool = False) -> Check:
    def check(value: Any, key: str) -> Any:
        if value is None and nullable:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise RecipeError(f"must be an integer, got {_describe(value)}", key=key)
        if minimum is not None and value < minimum:
            raise RecipeError(f"must be >= {minimum}, got {value}", key=key)
        if maximum is not None and value > maximum:
            raise RecipeError(f"must be <= {maximum}, got {value}", key=key)
        return value

    return check


# ------------------------------------------------------------ bounds
#: seeds (``seed``, ``train.seed``) are < 2**63: torch's generators take 64-bit seeds, and numpy's SeedSequence
#: entropy of a seed is then at most two 32-bit words (ccdp/config/seeds.py, ccdp/tasks/scenarios.py)
SEED_LIMIT = 2**63
#: generous fixed caps of the counts no memory estimate covers (the shipped recipes stay far below them)
MAX_WIDTH = 2**20  # a network's integer option (hidden width, embedding size, kernel): 1 048 576
MAX_BATCH = 2**20  # rows of a training batch, scenes rolled out at once
MAX_EPISODES = 10**6  # demonstration / evaluation episodes
MAX_ATTEMPTS = 10**4  # attempts per episode (eval.max_attempts): each is a rollout segment and a curve point
MAX_SAMPLES = 2**16  # chunks drawn per scene (candidates.count), SMC particles, sets and slots
MAX_STEPS = 10**5  # diffusion steps, corrector steps, noise levels
MAX_OPTIMIZER_STEPS = 10**9  # train.steps, train.epochs


def machine_memory() -> int:
    """This machine's physical memory in bytes (64 GiB where the system does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return 64 * 2**30


def gib(size: float) -> str:
    return f"{size / 2**30:.3g} GiB"


def seed(nullable: bool = False) -> Check:
    """A seed: an integer, 0 <= s < 2**63 (:data:`SEED_LIMIT`)."""
    def check(value: Any, key: str) -> Any:
        value = integer(0, nullable=nullable)(value, key)
        if value is not None and value >= SEED_LIMIT:
            raise RecipeError(f"must be < 2**63 (a 63-bit seed), got {value}", key=key)
        return value

    return check


def number(minimum: float | None = None, maximum: float | None = None, *, above: float | None = None,
           below: float | None = None, nullable: bool = False) -> Check:
    """A finite real number (bool is not a number) in [minimum, maximum], (above, below)."""

    def check(value: Any, key: str) -> Any:
        if value is None and nullable:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise RecipeError(f"must be a finite number, got {_describe(value)}", key=key)
        for bound, ok, word in ((minimum, lambda b: value >= b, ">="), (maximum, lambda b: value <= b, "<="),
                                (above, lambda b: value > b, ">"), (below, lambda b: value < b, "<")):
            if bound is not None and not ok(bound):
                raise RecipeError(f"must be {word} {bound:g}, got {value:g}", key=key)
        return float(value)

    return check


def choice(*options: str) -> Check:
    def check(value: Any, key: str) -> Any:
        if value not in options or not isinstance(value, str):
            raise RecipeError(f"must be one of {', '.join(options)}, got {_describe(value)}", key=key)
        return value

    return check


def boolean(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        raise RecipeError(f"must be true or false, got {_describe(value)}", key=key)
    return value


def text(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value:
        raise RecipeError(f"must be a non-empty string, got {_describe(value)}", key=key)
    return value


def name(value: Any, key: str) -> str:
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value):
        raise RecipeError(f"must be a name (letters, digits, _), got {_describe(value)}", key=key)
    return value


def mapping(value: Any, key: str) -> dict:
    if not isinstance(value, Mapping):
        raise RecipeError(f"must be a mapping, got {_describe(value)}", key=key)
    return dict(value)


def sequence(value: Any, key: str) -> list:
    if not isinstance(value, (list, tuple)):
        raise RecipeError(f"must be a list, got {_describe(value)}", key=key)
    return list(value)


def integer_list(minimum: int, maximum: int | None = None) -> Check:
    def check(value: Any, key: str) -> list[int]:
        items = sequence(value, key)
        if not items:
            raise RecipeError("must not be empty", key=key)
        return [integer(minimum, maximum)(item, f"{key}[{i}]") for i, item in enumerate(items)]

    return check


# ------------------------------------------------------------ command line
def cli_int(value: Any, flag: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """A command-line integer (given as text or int), checked as strictly as a recipe's."""
    if isinstance(value, str):
        try:
            value = int(value.strip())
        except ValueError:
            raise RecipeError(f"must be an integer, got {value!r}", key=flag) from None
    return integer(minimum, maximum)(value, flag)


def cli_int_list(value: Any, flag: str, minimum: int | None = None, maximum: int | None = None) -> list[int]:
    """A comma-separated list of integers (``0,1,2``), each checked; not empty, no repeats."""
    if not isinstance(value, str) or not value.strip():
        raise RecipeError(f"must be a comma-separated list of integers, got {value!r}", key=flag)
    items = [item.strip() for item in value.split(",")]
    if any(not item for item in items):
        raise RecipeError(f"must be a comma-separated list of integers, got {value!r}", key=flag)
    out = [cli_int(item, flag, minimum, maximum) for item in items]
    if len(set(out)) != len(out):
        raise RecipeError(f"lists a value twice: {value!r}", key=flag)
    return out


# ------------------------------------------------------------ keys that have an effect
def train_keys_have_effect(given: Any, key: str) -> None:
    """``steps`` replaces ``epochs``: a ``train`` mapping that gives both would silently ignore ``epochs``."""
    if not isinstance(given, Mapping):
        return
    if given.get("steps") is not None and given.get("epochs") is not None:
        raise RecipeError(f"has no effect: {key}.steps ({given['steps']}) replaces epochs; give one of the two "
                          f"(or set {key}.steps to null to train by epochs)", key=f"{key}.epochs")


def resolve_train(given: Any, train: dict, key: str) -> dict:
    """The resolved ``train`` section: with ``steps`` given, ``epochs`` is null (it has no effect) rather than
    its default, so the saved recipe says what training does; one of the two must be set."""
    given = given if isinstance(given, Mapping) else {}
    if train.get("steps") is not None and given.get("epochs") is None:
        train["epochs"] = None
    if train.get("steps") is None and train.get("epochs") is None:
        raise RecipeError("give train.epochs or train.steps (both are null)", key=f"{key}.steps")
    return train


def first_line(error: BaseException) -> str:
    """The first non-empty line of an exception's message (error messages stay one line)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return " ".join(lines[:1]) if lines else type(error).__name__
