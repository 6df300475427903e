"""The seed scheme, written down once: every random stream of a run follows from two numbers of the recipe.

- ``seed`` (top level) chooses what the policy is tested on: the demonstrations (the ``demo`` scenario stream
  of :mod:`ccdp.tasks.scenarios`), the evaluation scenarios (the ``val`` and ``test`` streams) and the policy's
  noise (:func:`ccdp.evaluate.rollout.policy_seed`, one stream per split).
- ``train.seed`` (default: ``seed``) chooses the networks. Every stream of one network is derived from it and a
  name, so that it does not depend on the order the networks are trained in (:class:`NetworkSeeds`):

  ============== =========================================================
  ``NAME/init``  the network's initialization
  ``NAME``       the batches of its demonstrations phase
  ``NAME/recovery``  the batches of its recovery phase (a network with a ``recovery`` source)
  ``NAME/recoveryI`` the synthesis of its I-th data source
  ``NAME/check`` the hole check of the trained recovery expert
  ``key_encoder`` a learned key feature's encoder (``failures.feature: learned``), fitted before any network
  ============== =========================================================

  A fitting's validation loss draws from ``derive(batches, "validation")``, so the training stream is untouched.

Two training seeds on the same demonstrations and scenarios therefore differ in their networks only.
"""

from __future__ import annotations

import dataclasses
import zlib


def derive(seed: int, name: str) -> int:
    """The seed of the stream ``name`` under ``seed``: a 31-bit number, independent of any ordering."""
    return (int(seed) * 1_000_003 + zlib.crc32(name.encode())) % (2**31)


@dataclasses.dataclass(frozen=True)
class NetworkSeeds:
    """Every seed one network's training uses (module docstring)."""

    name: str
    train_seed: int

    @property
    def init(self) -> int:
        return derive(self.train_seed, self.name + "/init")

    @property
    def demos(self) -> int:
        return derive(self.train_seed, self.name)

    @property
    def recovery(self) -> int:
        return derive(self.train_seed, self.name + "/recovery")

    @property
    def check(self) -> int:
        return derive(self.train_seed, self.name + "/check")

    def synthesis(self, index: int) -> int:
        return derive(self.train_seed, f"{self.name}/recovery{index}")


def train_seed_of(cfg_train: dict, seed: int) -> int:
    """``train.seed``, defaulting to the recipe's ``seed``."""
    value = cfg_train.get("seed")
    return int(seed) if value is None else int(value)
