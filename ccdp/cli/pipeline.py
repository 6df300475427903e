"""``ccdp run``: record the demonstrations, train the recipe's experts and evaluate them, into one run folder."""

from __future__ import annotations

from pathlib import Path

import torch

from ccdp.runs.loading import load_run
from ccdp.config.schema import Recipe
from ccdp.errors import CCDPError
from ccdp.evaluate.rollout import evaluate
from ccdp.util.devices import resolve_device
from ccdp.util.files import write_json


def check_fresh(out: Path) -> None:
    """Refuse to train over a finished run (nothing already on disk is lost without --overwrite)."""
    if (Path(out) / "TRAINED").exists():
        raise CCDPError(f"{out}: already holds a trained run; pass --overwrite or choose another --out")


def run_recipe(recipe: Recipe, out: str | Path, *, seed: int | None = None, progress: bool = True,
               overwrite: bool = False, device: str | torch.device | None = None, workers: int = 1) -> dict:
    """demos + train + eval (test split) in one go; writes RUN/demos, the trained run and RUN/results.json.

    Training and the policy's sampling run on ``device``; the evaluation's scenes over ``workers`` processes.
    A finished run at ``out`` is refused unless ``overwrite``; then the new run is built in a sibling
    folder and renamed over the old one whole (nothing of the old run survives, nothing is lost if it fails).
    """
    from ccdp.runs.directory import replace_whole

    out = Path(out)
    device = resolve_device(device)
    if int(workers) < 1:
        raise CCDPError(f"--workers: must be >= 1, got {workers}")
    if not overwrite:
        check_fresh(out)
    seed = recipe.seed if seed is None else seed
    build = lambda target: _run_into(recipe, Path(target), seed, progress, device, int(workers))  # noqa: E731
    return replace_whole(out, build) if overwrite and out.exists() else build(out)


def _run_into(recipe: Recipe, out: Path, seed: int, progress: bool, device: torch.device, workers: int) -> dict:
    from ccdp.demos.dataset import record_requested, save_demos
    from ccdp.train.loop import train_run

    demos, meta = record_requested(recipe.plan.demos, seed=seed, progress=progress)
    save_demos(demos, meta, out / "demos")
    train_run(recipe, out, demos, progress=progress, demos_meta=meta, device=device)
    result = evaluate(load_run(out, recipe=recipe), int(recipe.eval["episodes"]), seed, progress=progress, device=device, workers=workers)
    write_json(result, out / "results.json")
    return result
