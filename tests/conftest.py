"""Test configuration: make the helper modules in tests/ (e.g. ``plugin_expert_mod``) importable."""

import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (torchrl does), for headless rendering

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))


@pytest.fixture(scope="module")
def one_thread():
    """Large elementwise batches: one torch thread is faster than two contended ones."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
