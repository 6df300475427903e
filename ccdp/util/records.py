"""Records of what a result follows from: plain values, library versions, hashes and checksums, and the first
difference between two records."""

from __future__ import annotations

import hashlib
import json
import zlib
from typing import Any

import torch


def plain(obj: Any) -> Any:
    """``obj`` as plain JSON values (what a checkpoint stores and compares)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def versions() -> dict[str, str]:
    import ccdp

    return {"ccdp": str(ccdp.__version__), "torch": str(torch.__version__)}  # plain str (TorchVersion does not unpickle)


def text_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def tensor_crc(*tensors: torch.Tensor) -> int:
    """crc32 over the bytes of ``tensors`` (a fingerprint of normalizers or data)."""
    crc = 0
    for t in tensors:
        crc = zlib.crc32(t.detach().cpu().contiguous().numpy().tobytes(), crc)
    return crc


def first_difference(old: Any, new: Any, key: str = "") -> str | None:
    """The first key path where two plain values differ (``train.steps: 4000 -> 2000``), or None."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new), key=str):
            sub = f"{key}.{k}" if key else str(k)
            if k not in old or k not in new:
                return f"{sub}: {'(none)' if k not in old else old[k]} -> {'(none)' if k not in new else new[k]}"
            found = first_difference(old[k], new[k], sub)
            if found:
                return found
        return None
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        for i, (a, b) in enumerate(zip(old, new)):
            found = first_difference(a, b, f"{key}[{i}]")
            if found:
                return found
        return None
    return None if old == new else f"{key or 'value'}: {old} -> {new}"
