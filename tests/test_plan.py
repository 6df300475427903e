"""The compiled plan (ccdp/config/plan.py) and the seed scheme (ccdp/config/seeds.py)."""

import zlib
from pathlib import Path

import pytest

from ccdp.config.load import load_recipe
from ccdp.config.plan import compile_recipe, steps_of
from ccdp.config.seeds import NetworkSeeds, derive

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def test_a_recipe_is_compiled_once_and_a_copy_compiles_its_own():
    import copy
    import pickle

    recipe = load_recipe(RECIPES / "reach2d" / "ccdp.yaml")
    assert recipe.plan is recipe.plan  # one plan per recipe: every stage reads the same schedule and seeds
    assert copy.deepcopy(recipe).plan is not recipe.plan
    assert pickle.loads(pickle.dumps(recipe)).plan.train_seed == recipe.plan.train_seed  # a task process


def test_the_seed_scheme_is_the_documented_formula():
    """(train_seed · 1 000 003 + crc32(name)) mod 2^31, per stream name (docs/design.md, the seed scheme)."""
    formula = lambda seed, name: (seed * 1_000_003 + zlib.crc32(name.encode())) % 2**31  # noqa: E731
    seeds = NetworkSeeds("recovery", 7)
    assert seeds.init == formula(7, "recovery/init") and seeds.demos == formula(7, "recovery")
    assert seeds.recovery == formula(7, "recovery/recovery") and seeds.check == formula(7, "recovery/check")
    assert seeds.synthesis(2) == formula(7, "recovery/recovery2")
    assert derive(7, "recovery") == seeds.demos


def test_the_plan_resolves_seeds_steps_dependencies_and_evaluation():
    recipe = load_recipe(RECIPES / "reach2d" / "ccdp.yaml", overrides=["seed=3", "train.seed=5"])
    plan = recipe.plan
    assert plan.train_seed == 5 and plan.demos.seed == 3
    assert set(plan.networks) == set(recipe.networks())
    recovery = plan.networks["recovery"]
    assert recovery.seeds == NetworkSeeds("recovery", 5)
    assert recovery.synthesizes and not recovery.single_phase
    data = recipe.experts["recovery"]["data"]
    assert recovery.dependencies == {recipe.network_of(data["prior"]), recipe.network_of(data["state"])} - {"recovery"}
    assert plan.networks["prior"].dependencies == frozenset() and plan.networks["prior"].single_phase
    info = plan.task.cls
    assert plan.evaluation.max_steps == recipe.eval["max_attempts"] * getattr(info, "chunks_per_attempt", 1)
    assert plan.schedule.num_steps == recipe.diffusion["steps"]
    # the recipe's share of a record names the seeds the fitting uses
    assert plan.networks["prior"].record["seed"] == plan.networks["prior"].seeds.demos
    assert plan.networks["prior"].record["init_seed"] == plan.networks["prior"].seeds.init


@pytest.mark.parametrize("train, rows, steps", [
    ({"steps": 40, "epochs": 3, "batch_size": 32}, 1000, 40),     # steps win
    ({"steps": None, "epochs": 3, "batch_size": 32}, 100, 12),    # 3 × ceil(100 / 32)
    ({"steps": None, "epochs": 2, "batch_size": 256}, 100, 2),    # a batch larger than the rows: one per epoch
])
def test_steps_of_one_fitting(train, rows, steps):
    assert steps_of(train, rows) == steps


def test_compile_recipe_is_deterministic():
    recipe = load_recipe(RECIPES / "button_pressing" / "ccdp.yaml", quick=True)
    a, b = compile_recipe(recipe), compile_recipe(recipe)
    assert {n: p.record for n, p in a.networks.items()} == {n: p.record for n, p in b.networks.items()}
    assert (a.schedule.betas == b.schedule.betas).all()
