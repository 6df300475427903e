"""An expert's checkpoint in a run: saved atomically with what its weights follow from, loaded with
``weights_only=True`` and checked against the recipe's noise schedule."""

from __future__ import annotations

from pathlib import Path

from ccdp.config.plan import Plan
from ccdp.errors import CheckpointError
from ccdp.experts import Expert
from ccdp.experts.checkpoint import check_schedule
from ccdp.runs.directory import expert_path
from ccdp.util.files import CHECKPOINT_FORMAT, atomic_save, safe_load
from ccdp.util.records import plain, versions


def save_expert(run: Path, name: str, expert: Expert, spec: dict, *, record: dict | None = None,
                schedule: dict | None = None, recipe_hash: str | None = None, path: Path | None = None) -> None:
    atomic_save({"format": CHECKPOINT_FORMAT, "name": name, "spec": plain(spec), "record": record,
                 "diffusion": schedule, "versions": versions(), "recipe_hash": recipe_hash,
                 "state_dict": expert.state_dict(), "train_state": _without_ema(getattr(expert, "train_state", None))},
                path or expert_path(run, name))


def _without_ema(state: dict | None) -> dict | None:
    """A finished training's state, less its EMA weights: they are the checkpoint's ``state_dict``."""
    return None if state is None else {k: v for k, v in state.items() if k != "ema"}


def load_expert_weights(run: Path, name: str, expert: Expert, plan: Plan, path: Path | None = None) -> dict:
    """Load a checkpoint's (EMA) weights into ``expert``; returns the checkpoint.

    Refuses experts trained on another noise schedule than the plan's."""
    path = path or expert_path(run, name)
    state = safe_load(path)
    if state.get("diffusion"):
        check_schedule(state["diffusion"], plan.recipe.diffusion, plan.schedule.betas, str(path))
    check_parameterization(state.get("spec"), plan.recipe.networks().get(name, {}), name, path)
    try:
        expert.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{path}: does not match the recipe's expert '{name}' "
                              f"({str(err).splitlines()[0]})") from None
    expert.eval()
    return state


def check_parameterization(stored: dict | None, spec: dict, name: str, path: Path) -> None:
    """Refuse weights trained for another field (ε, energy, velocity) than the recipe's expert asks for: the
    same numbers would be read as another quantity."""
    if not isinstance(stored, dict):
        return
    trained, asked = stored.get("parameterization", "eps"), spec.get("parameterization", "eps")
    if trained != asked:
        raise CheckpointError(f"{path}: expert '{name}' was trained with parameterization {trained}, the recipe "
                              f"asks for {asked} (experts.{name}.parameterization); train a run for it")
