"""ccdp: composition of conditional diffusion policies with guided sampling."""

import os

# Headless MuJoCo rendering: must be set before anything imports mujoco (torchrl does).
os.environ.setdefault("MUJOCO_GL", "egl")

# One seed, the same weights on every x86-64 CPU: oneDNN, which runs torch's CPU convolutions (the temporal
# UNets), rounds differently with AVX-512 kernels than with AVX2 ones, and the rounding grows over training
# (object packing's quick DP packs 12 % instead of 9). Capped at AVX2 unless the user chose (``ALL`` lifts it;
# on an AVX-512 CPU a UNet step is then about 2x faster, a whole training 1.2x: benchmarks/cpu_isa_cost.py). Read at the first convolution, so setting it here,
# after torch is imported, still holds.
if "ONEDNN_MAX_CPU_ISA" not in os.environ:
    os.environ.setdefault("DNNL_MAX_CPU_ISA", "AVX2")

__version__ = "0.1.0"
