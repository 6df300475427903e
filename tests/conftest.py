"""Test configuration: make the helper modules in tests/ (e.g. ``plugin_expert_mod``) importable."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (torchrl does), for headless rendering

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))
