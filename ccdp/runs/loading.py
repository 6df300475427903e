"""Loading a finished run: the recipe's networks built (views share them) and their weights loaded."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from ccdp.config.load import load_recipe
from ccdp.config.schema import Recipe
from ccdp.errors import CheckpointError
from ccdp.experts import Expert, ExpertView, build_expert
from ccdp.runs.checkpoints import load_expert_weights
from ccdp.runs.normalizers import Normalizers, load_normalizers


def build_networks(recipe: Recipe) -> dict[str, Expert]:
    """Every expert of the recipe, untrained: typed experts own networks, views share them.

    Each network is initialized under its own seed (the plan's ``NetworkSeeds.init``), inside a forked RNG: the
    global RNG is left as it was."""
    plan = recipe.plan
    shapes = recipe.condition_shapes()
    experts: dict[str, Expert] = {}
    for name, spec in recipe.networks().items():
        with torch.random.fork_rng(devices=[]):  # every shape the recipe provides, as recipe checking does
            torch.manual_seed(plan.networks[name].seeds.init)
            experts[name] = build_expert(spec, action_shape=recipe.action_shape, condition_shapes=shapes, name=name,
                                         schedule=plan.schedule)
    for name, spec in recipe.experts.items():
        if "from" in spec:
            experts[name] = ExpertView(experts[spec["from"]], conditions=list(spec.get("conditions", [])), name=name)
        elif "residual" in spec:
            experts[name].core.set_residual_base(experts[spec["residual"]].core)  # mlp: zero_init starts Δ at 0
    return experts


@dataclasses.dataclass
class TrainedRun:
    """A run directory, loaded: the resolved recipe, its experts (weights loaded) and normalizers."""

    path: Path
    recipe: Recipe
    experts: dict[str, Expert]
    normalizers: Normalizers

    def __post_init__(self):
        if self.normalizers is not None:  # a run assembled by hand may carry none (its experts need none then)
            self.normalizers.attach_to(self.experts)


def load_run(path: str | Path, device: str | torch.device | None = None, recipe: Recipe | None = None) -> TrainedRun:
    """A finished run; its experts and normalizers on ``device`` (default: the CPU). Checkpoints are read onto the
    CPU (``map_location``) whatever device they were trained on, then moved.

    ``recipe``: the recipe the caller just trained the run from (its plan is reused instead of reading and
    compiling RUN/recipe.yaml again); refused unless it is the one the run holds."""
    path = Path(path)
    if not (path / "recipe.yaml").is_file():
        raise CheckpointError(f"{path}: not a ccdp run directory (no recipe.yaml); train one with `ccdp train`")
    if recipe is None:
        recipe = load_recipe(path / "recipe.yaml")
    elif (path / "recipe.yaml").read_text() != recipe.to_yaml():
        raise CheckpointError(f"{path}: holds another recipe than the one given")
    if not (path / "TRAINED").exists():
        raise CheckpointError(f"{path}: training did not finish; continue it with `ccdp train ... --resume`")
    experts = build_networks(recipe)
    for name in recipe.networks():
        load_expert_weights(path, name, experts[name], recipe.plan)
    normalizers = load_normalizers(path, recipe)
    if device is not None:
        for expert in experts.values():
            expert.to(device)
        normalizers.to(device)
    return TrainedRun(path, recipe, experts, normalizers)
