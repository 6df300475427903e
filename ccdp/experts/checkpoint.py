"""Checkpoint files: atomic writes, ``torch.load(weights_only=True)`` reads, and what a checkpoint records.

Every expert checkpoint (``RUN/experts/NAME.pt``) carries, beside its weights:

- ``record``: what the weights were trained from (the expert's resolved spec and training settings, its
  seed, the diffusion schedule, the normalizers, the data) — ``--resume`` keeps an expert only when the
  recipe gives the same record;
- ``diffusion``: the training noise schedule (its recipe section and its β's), checked on load;
- ``versions`` (ccdp, torch) and ``recipe_hash`` (of the resolved recipe it was trained with);
- ``train_state``: raw weights, optimizer, LR schedule, step and RNG state (an in-progress checkpoint
  ``NAME.partial.pt`` has the same, to continue an interrupted training mid-way).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zlib
from pathlib import Path
from typing import Any

import torch

from ccdp.errors import CheckpointError

CHECKPOINT_FORMAT = 1


def atomic_write(path: str | Path, write) -> Path:
    """``write(tmp_path)`` into a temporary file beside ``path``, then rename: never a half-written file.

    The file gets mode 0644 (mkstemp's 0600 is for temporaries, not for results others read)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json(obj: dict, path: str | Path) -> Path:
    """JSON, written atomically (:func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2) + "\n"))


def atomic_save(obj, path: Path) -> None:
    """torch.save, written atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: torch.save(obj, tmp))


def safe_load(path: Path) -> dict:
    """torch.load(weights_only=True) with a clear error for a missing or corrupt file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: missing checkpoint")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001  (any unpickling failure is a corrupt file)
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(err).__name__})") from None
    if not isinstance(obj, dict) or obj.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a ccdp checkpoint (format {CHECKPOINT_FORMAT})")
    return obj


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


# ------------------------------------------------------------------ the diffusion schedule
def schedule_record(diffusion: dict, betas: torch.Tensor) -> dict:
    """What defines the training schedule: its recipe section and its β's."""
    return {"config": plain(diffusion), "betas": betas.detach().cpu().clone()}


def describe_schedule(config: dict) -> str:
    extra = ", ".join(f"{k} {v}" for k, v in sorted(config.items()) if k not in ("schedule", "steps"))
    return f"{config.get('schedule')}/{config.get('steps')} steps" + (f" ({extra})" if extra else "")


def check_schedule(stored: dict | None, diffusion: dict, betas: torch.Tensor, where: str) -> None:
    """Refuse experts trained on another noise schedule than the recipe's ``diffusion`` (sampler settings such
    as DDIM steps may change; the training schedule may not)."""
    if not stored:
        return  # a checkpoint from before schedules were recorded
    config = stored.get("config", {})
    old = stored.get("betas")
    if isinstance(old, torch.Tensor) and old.shape == betas.shape and torch.allclose(old, betas.cpu(), atol=1e-7):
        return
    asked = plain(diffusion)
    changed = [f"diffusion.{k} {asked.get(k)}" for k in sorted(set(config) | set(asked)) if config.get(k) != asked.get(k)]
    raise CheckpointError(f"{where}: experts trained on {describe_schedule(config)}, the recipe asks for "
                          f"{', '.join(changed) or describe_schedule(asked)}; train a new run for that schedule")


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
