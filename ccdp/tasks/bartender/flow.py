"""The bartender's liquid: a geometric flow model driven by the real tilt joint (no MuJoCo part).

Volumes are in doses (a refilled bottle holds one ``DOSE``).

- Outflow: liquid reaches the mouth once the tilt exceeds ``pour_angle(V)``,
  which rises linearly from ``THETA_FULL`` (49°, a full bottle) to
  ``THETA_EMPTY`` (109°, the last drops); the outflow rate is
  ``Q_MAX · min(1, (tilt − pour_angle) / THETA_SAT)^1.5`` (a weir law).
- Stream: each physics step's parcel leaves the mouth with the hand's velocity
  plus ``EXIT_SPEED`` along the bottle's axis and falls ballistically from the
  mouth's height to the rim plane; it lands in the cup whose opening contains
  that point, or on the table (spilled). Its flight time is not waited for.
- Cups: a cup holds ``CAPACITY`` doses; what goes in beyond that runs over the
  rim. A cup is filled once its level reaches ``FILL_LEVEL``, so one full pour
  fills an empty cup and a second one into a filled cup overflows by 0.4 dose.

:class:`PourLedger` integrates one attempt's parcels and judges the attempt
(:class:`Pour`, with its verdict ``filled`` / ``overflow`` / ``miss`` / ``dry``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

DOSE = 1.0
THETA_FULL = 0.85  # rad: a full bottle starts to pour
THETA_EMPTY = 1.9  # rad: the last drops need this tilt
THETA_SAT = 0.5  # rad beyond the pour angle at which the outflow saturates
Q_MAX = 5.0  # doses / s at saturation
EXIT_SPEED = 0.25  # m/s of the stream along the bottle's axis at the mouth
GRAVITY = 9.81

CAPACITY = 1.6  # doses a cup holds up to its rim
FILL_LEVEL = 0.7  # doses: the cup is filled
OVERFLOW_TOL = 0.05  # doses over the rim that count as an overflow
POURED_MIN = 0.05  # doses: less than this came out, the attempt was dry


def pour_angle(volume: float) -> float:
    """The tilt (rad) at which the liquid of a bottle holding ``volume`` doses reaches the mouth."""
    fill = min(max(volume / DOSE, 0.0), 1.0)
    return THETA_FULL + (THETA_EMPTY - THETA_FULL) * (1.0 - fill)


def outflow_rate(tilt: float, volume: float) -> float:
    """Doses per second leaving the mouth at ``tilt`` (weir law above the pour angle)."""
    if volume <= 0.0:
        return 0.0
    excess = tilt - pour_angle(volume)
    return 0.0 if excess <= 0.0 else Q_MAX * min(1.0, excess / THETA_SAT) ** 1.5


def landing_point(x: float, y: float, vx: float, vy: float, tilt: float, drop: float) -> tuple[float, float]:
    """Where a parcel leaving the mouth at (x, y) with the hand's velocity (vx, vy) lands ``drop`` m lower.

    The parcel adds EXIT_SPEED along the bottle's axis (sin tilt, 0, cos tilt) and falls ballistically.
    """
    vx = vx + EXIT_SPEED * math.sin(tilt)
    vz = EXIT_SPEED * math.cos(tilt)
    t = (vz + math.sqrt(vz * vz + 2.0 * GRAVITY * drop)) / GRAVITY
    return x + vx * t, y + vy * t


@dataclasses.dataclass
class Pour:
    """What one attempt's pour did (``env.last_pour[i]``)."""

    verdict: str  # "filled", "overflow", "miss" or "dry"
    poured: float  # doses that left the bottle
    delivered: np.ndarray  # [cups] doses that went into each cup (overflow included)
    overflow: float  # doses that ran over a rim
    spilled: float  # doses that landed on the table
    filled: list  # indices of the cups this attempt filled
    landing: np.ndarray  # [2] where the pour ended (the key feature)
    max_tilt: float  # the largest tilt reached (rad)
    levels_before: np.ndarray  # [cups] the cups' levels when the attempt began


class PourLedger:
    """One attempt's bookkeeping of the liquid: parcels out of the bottle, into cups or onto the table."""

    def __init__(self, levels: np.ndarray, opening_radius: float):
        self.levels_before = levels.copy()
        self.opening_radius = opening_radius
        self.poured = self.overflow = self.spilled = 0.0
        self.delivered = np.zeros_like(levels)
        self.landing_sum = np.zeros(2)
        self.spill_sum = np.zeros(2)
        self.max_tilt = -np.inf
        self.max_tilt_xy = np.zeros(2)

    def note_tilt(self, tilt: float, x: float, y: float) -> None:
        if tilt > self.max_tilt:
            self.max_tilt = tilt
            self.max_tilt_xy = np.array([x, y])

    def deposit(self, levels: np.ndarray, volume: float, where: tuple[float, float], cups: list) -> None:
        """A parcel of ``volume`` doses lands at ``where``: into the cup whose opening holds it (``levels`` rises,
        capped at CAPACITY: the rest runs over), else on the table."""
        x, y = where
        self.poured += volume
        self.landing_sum += (volume * x, volume * y)
        r2 = self.opening_radius ** 2
        for k, (cx, cy) in enumerate(cups):
            if (x - cx) ** 2 + (y - cy) ** 2 <= r2:
                break
        else:
            self.spilled += volume
            self.spill_sum += (volume * x, volume * y)
            return
        self.delivered[k] += volume
        levels[k] += volume
        if levels[k] > CAPACITY:
            self.overflow += levels[k] - CAPACITY
            levels[k] = CAPACITY

    def judge(self, levels: np.ndarray) -> Pour:
        """The attempt's verdict from the cups' levels now and when it began."""
        before = self.levels_before >= FILL_LEVEL
        newly = np.flatnonzero((levels >= FILL_LEVEL) & ~before).tolist()
        if self.overflow > OVERFLOW_TOL:
            verdict = "overflow"
        elif newly:
            verdict = "filled"
        elif self.poured < POURED_MIN:
            verdict = "dry"
        else:
            verdict = "miss"
        landing = self.landing_sum / self.poured if self.poured >= POURED_MIN else self.max_tilt_xy.copy()
        return Pour(verdict=verdict, poured=float(self.poured), delivered=self.delivered.copy(),
                    overflow=float(self.overflow), spilled=float(self.spilled), filled=newly,
                    landing=np.asarray(landing, dtype=float), max_tilt=float(self.max_tilt),
                    levels_before=self.levels_before.copy())
