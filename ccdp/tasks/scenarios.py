"""Scenario streams: the hidden scenario of an episode is a pure function of (task, split, seed, episode).

The splits ``demo`` (demonstrations), ``val`` (tuning) and ``test`` (reported) are separate streams, so
demonstrations, validation and test scenarios never share a generator.
"""

from __future__ import annotations

import zlib

import numpy as np

SPLITS = ("demo", "val", "test")


def scenario_seed(task: str, split: str, seed: int, episode: int) -> np.random.SeedSequence:
    """The seed of episode ``episode``'s hidden scenario: a pure function of (task, split, seed, episode)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return np.random.SeedSequence([zlib.crc32(task.encode()), SPLITS.index(split), int(seed), int(episode)])
