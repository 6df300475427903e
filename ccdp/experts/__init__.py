"""Experts: conditional denoisers ε_θ(a^k, k, c) as TensorDict modules.

Built-in types (``type:`` in a recipe): ``mlp``, ``unet``, and ``set_mlp`` / ``set_unet`` (set-conditioned
recovery experts with an MLP or a temporal-UNet trunk, :mod:`ccdp.experts.set_recovery`). User code adds
more with :func:`register_expert`.
"""

from ccdp.experts.base import Expert, ExpertView
from ccdp.experts.registry import build_expert, build_experts, register_expert, registered_experts
from ccdp.experts.normalizer import Normalizer

# Importing the built-ins registers them.
from ccdp.experts import mlp as _mlp  # noqa: F401,E402
from ccdp.experts import unet as _unet  # noqa: F401,E402
from ccdp.experts import set_recovery as _set_recovery  # noqa: F401,E402

__all__ = [
    "Expert",
    "ExpertView",
    "Normalizer",
    "build_expert",
    "build_experts",
    "register_expert",
    "registered_experts",
]
