"""The one place ccdp mends Meta-World 3.1.1 for MuJoCo 4.

Meta-World 3.1.1 pins ``mujoco==3.3.0``; ccdp pins 4.0.1. In MuJoCo 4 a weld equality constraint has 12
parameters (``model.eq_data.shape[1]``), one more than in 3.x. ``SawyerMocapBase.reset_mocap_welds`` writes an
array of 11 into each weld row, so every Sawyer env fails while it is built: ``could not broadcast input array
from shape (11,) into shape (12,)``. :func:`apply` replaces that method with one that writes Meta-World's 11
values into the first 11 parameters and keeps the model's own 12th. Nothing else changes: the XMLs, rewards,
success functions and scripted policies stay as shipped.

``tests/test_metaworld.py`` fails when the mend stops being needed (the weld width is 11 again) or stops
working (a scripted expert no longer succeeds).
"""

from __future__ import annotations

import mujoco
import numpy as np

# What Meta-World 3.1.1 writes into every mocap weld (sawyer_xyz_env.py, SawyerMocapBase.reset_mocap_welds).
METAWORLD_WELD = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0])

_WELD_PROBE = """<mujoco><worldbody><body name="a" mocap="true"/>
<body name="b"><freejoint/><geom size=".1"/></body></worldbody>
<equality><weld body1="a" body2="b"/></equality></mujoco>"""


def weld_width() -> int:
    """How many parameters a weld constraint has in the installed MuJoCo (11 in 3.x, 12 in 4.0)."""
    return int(mujoco.MjModel.from_xml_string(_WELD_PROBE).eq_data.shape[1])


def needed() -> bool:
    """Whether the installed MuJoCo's welds are wider than the 11 values Meta-World writes."""
    return weld_width() > len(METAWORLD_WELD)


def _reset_mocap_welds(self) -> None:
    """Meta-World's weld reset, written into the first 11 parameters (the model keeps the rest)."""
    if self.model.nmocap > 0 and self.model.eq_data is not None:
        for i in range(self.model.eq_data.shape[0]):
            if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                self.model.eq_data[i, : len(METAWORLD_WELD)] = METAWORLD_WELD


def apply() -> None:
    """Mend ``SawyerMocapBase.reset_mocap_welds`` when the installed MuJoCo needs it (idempotent)."""
    from metaworld.sawyer_xyz_env import SawyerMocapBase

    if needed() and SawyerMocapBase.reset_mocap_welds is not _reset_mocap_welds:
        SawyerMocapBase.reset_mocap_welds = _reset_mocap_welds
