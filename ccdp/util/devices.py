"""``--device cpu | cuda | cuda:N``: the device string a user gives, checked against this machine.

Bad input is a :class:`~ccdp.errors.CCDPError` (exit 2, one line): a string that is not a device, CUDA
asked for on a machine without it, or a CUDA index this machine does not have.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from ccdp.errors import CCDPError

if TYPE_CHECKING:
    import torch

_DEVICE = re.compile(r"^(cpu|cuda)(?::(\d+))?$")


def resolve_device(device: str | torch.device | None, flag: str = "--device") -> torch.device:
    """The ``torch.device`` for ``cpu``, ``cuda`` or ``cuda:N`` (default, None: the CPU); ``cuda`` means the
    current CUDA device. Raises CCDPError naming ``flag`` for anything else or for CUDA this machine lacks."""
    import torch  # here, not above: the CLI imports this module before any heavy one

    if device is None:
        return torch.device("cpu")
    text = str(device).strip()
    match = _DEVICE.match(text)
    if match is None or (match.group(1) == "cpu" and match.group(2) not in (None, "0")):
        raise CCDPError(f"{flag}: must be cpu, cuda or cuda:N, got {text!r}")
    if match.group(1) == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        built = "a CPU-only build" if torch.version.cuda is None else f"CUDA {torch.version.cuda}, but no GPU is visible"
        raise CCDPError(f"{flag} {text}: CUDA is not available here (torch {torch.__version__}, {built}); "
                        "use --device cpu")
    index = torch.cuda.current_device() if match.group(2) is None else int(match.group(2))
    count = torch.cuda.device_count()
    if index >= count:
        raise CCDPError(f"{flag} {text}: this machine has {count} CUDA device(s), cuda:0 to cuda:{count - 1}")
    return torch.device("cuda", index)


def device_kwargs(device) -> dict:
    """``{"device": device}``, or nothing for the CPU (the default of every function that takes a device)."""
    return {} if device is None or str(device) == "cpu" else {"device": device}
