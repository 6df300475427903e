"""What an expert checkpoint records, and the check of its noise schedule (files: :mod:`ccdp.util.files`).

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

import torch

from ccdp.errors import CheckpointError
from ccdp.util.records import plain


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
