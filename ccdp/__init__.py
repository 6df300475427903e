"""ccdp: composition of conditional diffusion policies with guided sampling."""

import os

# Headless MuJoCo rendering: must be set before anything imports mujoco (torchrl does).
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
