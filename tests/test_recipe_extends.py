"""Recipes as deltas: ``extends``, the merged ``quick`` sections, ``null`` removing a section, the errors, and
every shipped recipe (one ``_base.yaml`` per task and the method files over it)."""

from __future__ import annotations

from pathlib import Path

import pytest

import shipped
import yaml
from test_recipe import cli, expected_key

from ccdp.config.load import load_recipe, resolve_recipe_dict
from ccdp.errors import RecipeError

HERE = Path(__file__).resolve().parent
RECIPES = HERE.parent / "recipes"
METHOD_FILES = shipped.method_recipes(params=False)

BASE = """\
task: reach2d
seed: 3
horizon: {history: 0, predict: 1, execute: 1}
experts:
  prior: {type: mlp, conditions: [], hidden: [8]}
  state: {type: mlp, conditions: [observation], hidden: [8]}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
failures: {feature: action, delta_z: 0.3, max_failures: 4}
sampler: {type: ddim, steps: 5}
train: {steps: 100, batch_size: 64, lr: 1.0e-3}
eval: {episodes: 10, max_attempts: 3}
quick:
  demos: {episodes: 20}
  train: {steps: 2}
"""


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def spelled_out(tmp_path: Path, name: str, cfg: dict) -> Path:
    """A recipe file with ``cfg`` written out in full (no ``extends``), under the same file stem."""
    return write(tmp_path / "spelled_out", name, yaml.safe_dump(cfg, sort_keys=False))


def test_a_sampler_of_another_type_replaces_the_base_sampler(tmp_path):
    """DDPM takes none of DDIM's options: ``sampler: {type: ddpm}`` over ``{type: ddim, steps: 5}`` is plain DDPM
    (the shipped ``*_ddpm.yaml``), in the recipe and in its ``quick`` section; the same type still merges."""
    write(tmp_path, "_base.yaml", BASE + "  sampler: {type: ddim, steps: 3}\n")
    delta = write(tmp_path, "ddpm.yaml", "extends: _base.yaml\nsampler: {type: ddpm}\n"
                                         "quick: {sampler: {type: dpm_solver, steps: 4}}\n")
    assert load_recipe(delta).sampler["type"] == "ddpm"
    assert set(load_recipe(delta).sampler) <= {"type", "clip_x0", "variance"}
    quick = load_recipe(delta, quick=True).sampler
    assert quick["type"] == "dpm_solver" and quick["steps"] == 4
    over_recipe = write(tmp_path, "q.yaml", "extends: _base.yaml\nquick: {sampler: {type: ddpm}}\n")
    assert set(load_recipe(over_recipe, quick=True).sampler) <= {"type", "clip_x0", "variance"}
    same = write(tmp_path, "same.yaml", "extends: _base.yaml\nsampler: {type: ddim, eta: 1.0}\n")
    assert load_recipe(same).sampler["steps"] == 5 and load_recipe(same).sampler["eta"] == 1.0


def test_an_expert_of_another_type_replaces_the_base_expert(tmp_path):
    """A UNet takes none of the MLP's options: ``experts: {prior: {type: unet, ...}}`` over an MLP prior keeps
    none of its ``hidden``, in a delta and in the ``quick`` section; the other experts and the same type merge."""
    write(tmp_path, "_base.yaml", BASE)
    delta = write(tmp_path, "unet.yaml", "extends: _base.yaml\n"
                                         "experts: {prior: {type: unet, conditions: [], down_dims: [8, 16]}}\n")
    prior = load_recipe(delta).experts["prior"]
    assert prior["type"] == "unet" and list(prior["down_dims"]) == [8, 16] and "hidden" not in prior
    assert load_recipe(delta).experts["state"]["hidden"] == [8]
    quick = write(tmp_path, "quick.yaml", "extends: _base.yaml\nquick:\n"
                                          "  experts: {state: {type: unet, conditions: [observation]}}\n")
    assert "hidden" in load_recipe(quick).experts["state"]
    state = load_recipe(quick, quick=True).experts["state"]
    assert state["type"] == "unet" and "hidden" not in state
    same = write(tmp_path, "same.yaml", "extends: _base.yaml\nexperts: {prior: {type: mlp, hidden: [4]}}\n")
    assert load_recipe(same).experts["prior"]["hidden"] == [4] and load_recipe(same).experts["prior"]["conditions"] == []


def test_delta_merges_over_its_base_and_wins(tmp_path):
    write(tmp_path, "_base.yaml", BASE)
    delta = write(tmp_path, "delta.yaml", "extends: _base.yaml\nmethod: mine\n"
                                          "train: {steps: 7}\neval: {episodes: 4}\nsampler: {steps: 8}\n")
    recipe = load_recipe(delta)
    assert recipe.method == "mine" and recipe.seed == 3
    assert recipe.train["steps"] == 7 and recipe.train["lr"] == 1.0e-3 and recipe.train["batch_size"] == 64
    assert recipe.eval["episodes"] == 4 and recipe.eval["max_attempts"] == 3
    assert recipe.sampler["type"] == "ddim" and recipe.sampler["steps"] == 8  # a mapping merges key by key
    assert "extends" not in recipe.cfg and recipe.source == str(delta)
    whole = yaml.safe_load(BASE)
    whole.update(method="mine", train={"steps": 7, "batch_size": 64, "lr": 1.0e-3},
                 eval={"episodes": 4, "max_attempts": 3}, sampler={"type": "ddim", "steps": 8})
    assert load_recipe(spelled_out(tmp_path, "delta.yaml", whole)).cfg == recipe.cfg
    # a list is replaced, not merged
    terms = write(tmp_path, "terms.yaml", "extends: _base.yaml\ngraph: {terms: [{expert: state, weight: 2.0}]}\n")
    assert load_recipe(terms).graph == {"base": "prior", "terms": [{"expert": "state", "weight": 2.0}]}


def test_nested_extends_and_lists_resolve_against_the_naming_file(tmp_path, monkeypatch):
    write(tmp_path, "common/root.yaml", BASE)
    write(tmp_path, "sub/middle.yaml", "extends: ../common/root.yaml\ntrain: {steps: 50, lr: 2.0e-3}\n")
    top = write(tmp_path, "top.yaml", "extends: sub/middle.yaml\ntrain: {steps: 9}\n")
    monkeypatch.chdir(tmp_path / "common")  # paths are relative to the file that names them, not to the cwd
    recipe = load_recipe(top)
    assert (recipe.train["steps"], recipe.train["lr"], recipe.train["batch_size"]) == (9, 2.0e-3, 64)
    assert recipe.method == "top"  # the default method name is the stem of the file asked for
    write(tmp_path, "x.yaml", "eval: {episodes: 5}\nseed: 1\n")
    write(tmp_path, "y.yaml", "eval: {episodes: 6}\n")
    both = write(tmp_path, "both.yaml", "extends: [common/root.yaml, x.yaml, y.yaml]\n")
    recipe = load_recipe(both)
    assert (recipe.eval["episodes"], recipe.seed) == (6, 1)  # merged in order: the later base wins


def test_quick_sections_merge_and_apply_once_before_overrides(tmp_path):
    write(tmp_path, "_base.yaml", BASE)
    delta = write(tmp_path, "delta.yaml", "extends: _base.yaml\nquick:\n  train: {steps: 3, batch_size: 16}\n"
                                          "  eval: {episodes: 2}\n")
    full = load_recipe(delta)
    assert full.cfg["quick"] == {"demos": {"episodes": 20}, "train": {"steps": 3, "batch_size": 16},
                                 "eval": {"episodes": 2}}
    assert full.train["steps"] == 100  # kept, not applied
    quick = load_recipe(delta, quick=True)
    assert (quick.demos["episodes"], quick.train["steps"], quick.train["batch_size"], quick.eval["episodes"]) == \
        (20, 3, 16, 2)
    assert quick.train["lr"] == 1.0e-3 and "quick" not in quick.cfg
    assert load_recipe(delta, overrides=["train.steps=11"], quick=True).train["steps"] == 11
    whole = yaml.safe_load(BASE)
    whole["quick"] = full.cfg["quick"]
    same = spelled_out(tmp_path, "delta.yaml", whole)
    for q in (False, True):
        assert load_recipe(same, quick=q).to_yaml() == load_recipe(delta, quick=q).to_yaml()


def test_a_new_key_keeps_its_place_among_the_keys_it_is_written_next_to(tmp_path):
    write(tmp_path, "_base.yaml", BASE)
    appended = write(tmp_path, "appended.yaml", "extends: _base.yaml\nquick: {eval: {episodes: 2}}\n")
    assert list(load_recipe(appended).cfg["quick"]) == ["demos", "train", "eval"]  # as omegaconf appends it
    placed = write(tmp_path, "placed.yaml", "extends: _base.yaml\nquick: {demos: {}, eval: {episodes: 2}}\n")
    assert list(load_recipe(placed).cfg["quick"]) == ["demos", "eval", "train"]  # after the key it follows
    leading = write(tmp_path, "leading.yaml", "extends: _base.yaml\nquick: {eval: {episodes: 2}, demos: {}}\n")
    assert list(load_recipe(leading).cfg["quick"]) == ["eval", "demos", "train"]  # before the key it precedes
    assert load_recipe(placed).cfg["quick"]["demos"] == {"episodes": 20}  # {} merges nothing


def test_null_removes_a_section_as_if_the_base_never_had_it(tmp_path):
    base = BASE + "  candidates: {count: 2}\ncandidates: {count: 4, reject: false}\n" \
                  "selector: {regions: grid, bins: [2, 2]}\n"
    base = base.replace("conditions: [observation], hidden: [8]", "conditions: [observation, region], hidden: [8]")
    write(tmp_path, "_base.yaml", base)
    delta = write(tmp_path, "delta.yaml", "extends: _base.yaml\ncandidates: null\nselector: null\n"
                                          "experts: {state: {conditions: [observation]}}\n")
    never = yaml.safe_load(BASE)
    same = spelled_out(tmp_path, "delta.yaml", never)
    for q in (False, True):
        recipe = load_recipe(delta, quick=q)
        assert recipe.candidates is None and recipe.selector is None
        assert recipe.to_yaml() == load_recipe(same, quick=q).to_yaml()
    resolved = resolve_recipe_dict(delta)
    assert "candidates" not in resolved and "selector" not in resolved
    assert "candidates" not in resolved["quick"]  # the base's quick part of the section went with it
    # the delta's own quick may give the section back (in quick mode only)
    back = write(tmp_path, "back.yaml", "extends: _base.yaml\ncandidates: null\nquick: {candidates: {count: 3}}\n")
    assert load_recipe(back).candidates is None
    assert load_recipe(back, quick=True).candidates["count"] == 3


def test_null_keeps_its_meaning_where_it_has_one(tmp_path):
    write(tmp_path, "_base.yaml", BASE.replace("task: reach2d\n", "task: reach2d\nmethod: named\n")
          + "candidates: {count: 4, reject: false}\n")
    no_name = write(tmp_path, "no_name.yaml", "extends: _base.yaml\nmethod: null\n")
    assert load_recipe(no_name).method is None  # null: no method name (not the file's stem)
    in_quick = write(tmp_path, "in_quick.yaml", "extends: _base.yaml\nquick: {candidates: null}\n")
    assert load_recipe(in_quick).candidates["count"] == 4
    assert load_recipe(in_quick, quick=True).candidates is None  # inside quick: no candidates with --quick
    no_seed = write(tmp_path, "no_seed.yaml", "extends: _base.yaml\nseed: null\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(no_seed)
    assert info.value.key == "seed"  # a null seed is still not a seed


def test_extends_cycle_names_the_file_and_the_chain(tmp_path):
    a = write(tmp_path, "a.yaml", "extends: b.yaml\n")
    write(tmp_path, "b.yaml", "extends: a.yaml\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(a)
    assert (info.value.source, info.value.key) == (str(a), "extends")
    assert info.value.message == "extends cycle: a.yaml -> b.yaml -> a.yaml"
    itself = write(tmp_path, "itself.yaml", "extends: itself.yaml\n")
    with pytest.raises(RecipeError, match=r"extends cycle: itself.yaml -> itself.yaml$"):
        load_recipe(itself)
    # two bases sharing a base is no cycle
    write(tmp_path, "_root.yaml", BASE)
    write(tmp_path, "left.yaml", "extends: _root.yaml\nseed: 5\n")
    write(tmp_path, "right.yaml", "extends: _root.yaml\neval: {episodes: 7}\n")
    diamond = load_recipe(write(tmp_path, "diamond.yaml", "extends: [left.yaml, right.yaml]\n"))
    assert (diamond.seed, diamond.eval["episodes"]) == (3, 7)  # right.yaml's root seed merged last


def test_missing_base_names_the_file_that_extends_it(tmp_path):
    top = write(tmp_path, "top.yaml", "extends: nope.yaml\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(top)
    assert (info.value.source, info.value.key) == (str(top), "extends")
    assert info.value.message == f"no such recipe file {tmp_path / 'nope.yaml'}"
    write(tmp_path, "sub/middle.yaml", "extends: ../gone/base.yaml\n")
    outer = write(tmp_path, "outer.yaml", "extends: [top.yaml, sub/middle.yaml]\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(outer)
    assert (info.value.source, info.value.key) == (str(top), "extends")  # the first base's own missing base
    write(tmp_path, "top.yaml", BASE)
    with pytest.raises(RecipeError) as info:
        load_recipe(outer)
    assert (info.value.source, info.value.key) == (str(tmp_path / "sub" / "middle.yaml"), "extends")
    assert info.value.message == f"no such recipe file {tmp_path / 'gone' / 'base.yaml'}"


@pytest.mark.parametrize("value, key, words", [
    ("3", "extends", "must be a recipe file path or a list of them, got 3"),
    ("{file: b.yaml}", "extends", "must be a recipe file path or a list of them"),
    ("[b.yaml, 4]", "extends[1]", "must be a recipe file path, got 4"),
    ("''", "extends", "must be a recipe file path, got ''"),
    ("${seed}", "extends", "not an interpolation"),
])
def test_extends_must_be_paths(tmp_path, value, key, words):
    write(tmp_path, "b.yaml", BASE)
    path = write(tmp_path, "a.yaml", f"extends: {value}\nseed: 1\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert (info.value.source, info.value.key) == (str(path), key)
    assert words in info.value.message


def test_a_problem_inside_a_base_names_the_base(tmp_path):
    base = write(tmp_path, "_base.yaml", "task: reach2d\ntask: reach2d\n")
    delta = write(tmp_path, "delta.yaml", "extends: _base.yaml\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(delta)
    assert (info.value.source, info.value.key) == (str(base), "line 2")
    # a validation problem of the merged recipe names the file asked for
    write(tmp_path, "_base.yaml", BASE)
    write(tmp_path, "delta.yaml", "extends: _base.yaml\neval: {episodes: 0}\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(delta)
    assert (info.value.source, info.value.key) == (str(delta), "eval.episodes")


def test_a_mapping_cannot_extend():
    spec = {**yaml.safe_load(BASE), "extends": "base.yaml"}
    with pytest.raises(RecipeError) as info:
        load_recipe(spec)
    assert (info.value.source, info.value.key) == (None, "extends")
    assert "only a recipe file can extend" in info.value.message
    assert load_recipe({**spec, "extends": None}).seed == 3  # null: extends nothing


def test_resolve_recipe_dict_is_the_merged_recipe_before_validation(tmp_path):
    write(tmp_path, "_base.yaml", BASE + "demos:\n  episodes: ${eval.episodes}\n")
    delta = write(tmp_path, "delta.yaml", "extends: _base.yaml\neval: {episodes: 12}\n")
    plain = resolve_recipe_dict(delta)
    assert type(plain) is dict and "extends" not in plain
    assert plain["eval"] == {"episodes": 12, "max_attempts": 3}  # no defaults filled
    assert plain["demos"] == {"episodes": 12}  # interpolations resolved after the merge
    assert plain["quick"] == {"demos": {"episodes": 20}, "train": {"steps": 2}}
    quick = resolve_recipe_dict(delta, overrides=["train.lr=0.5"], quick=True)
    assert "quick" not in quick and quick["train"] == {"steps": 2, "batch_size": 64, "lr": 0.5}
    assert quick["demos"] == {"episodes": 20}
    assert load_recipe(delta).cfg["demos"] == {"episodes": 12}
    assert resolve_recipe_dict(yaml.safe_load(BASE))["seed"] == 3  # a mapping too
    with pytest.raises(RecipeError) as info:
        resolve_recipe_dict(tmp_path / "nope.yaml")
    assert (info.value.source, info.value.message) == (str(tmp_path / "nope.yaml"), "no such recipe file")


def test_recipe_check_reports_a_cycle_in_one_line():
    path = HERE / "recipes_bad" / "extends_cycle_a.yaml"
    run = cli("recipe", "check", "recipes_bad/extends_cycle_a.yaml")
    out, err = run.communicate(timeout=120)
    assert run.returncode == 2, err
    assert "Traceback" not in err and out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0] == (f"error: recipes_bad/extends_cycle_a.yaml: {expected_key(path)}: extends cycle: "
                        "extends_cycle_a.yaml -> extends_cycle_b.yaml -> extends_cycle_a.yaml")


def test_every_task_has_one_base_and_every_method_extends():
    tasks = sorted(p.name for p in shipped.task_folders())
    assert tasks and all((RECIPES / t / "_base.yaml").is_file() and (RECIPES / t / "ccdp.yaml").is_file()
                         for t in tasks)
    assert sorted(p.parent.name for p in RECIPES.glob("*/_*.yaml") if p.parent.name in tasks) == tasks
    for path in METHOD_FILES:
        assert "extends" in yaml.safe_load(path.read_text()), path


@pytest.mark.parametrize("path", shipped.method_recipes())
def test_shipped_method_recipes_load_with_and_without_quick(path):
    for quick in (False, True):
        recipe = load_recipe(path, quick=quick)
        assert recipe.task == path.parent.name and recipe.method == path.stem
        assert ("quick" in recipe.cfg) != quick
        assert "extends" not in recipe.cfg and "extends" not in resolve_recipe_dict(path, quick=quick)


def test_recipe_check_resolved_prints_what_a_run_stores(capsys, tmp_path):
    """`ccdp recipe check --resolved RECIPE` (README): the merged recipe, defaults filled, as RUN/recipe.yaml."""
    import yaml

    from ccdp.cli.parser import main
    from ccdp.config.load import load_recipe

    path = Path(__file__).resolve().parents[1] / "recipes" / "door_opening" / "ccdp.yaml"
    assert main(["recipe", "check", "--resolved", str(path), "--quick", "--set", "eval.episodes=7"]) == 0
    printed = capsys.readouterr().out
    expected = load_recipe(path, overrides=["eval.episodes=7"], quick=True)
    assert printed == expected.to_yaml()
    resolved = yaml.safe_load(printed)
    assert "extends" not in resolved and "quick" not in resolved and resolved["eval"]["episodes"] == 7
    assert resolved["demos"]["episodes"] == 200  # the base's quick size, merged in through the chain of bases
    again = tmp_path / "resolved.yaml"  # the printed recipe is a recipe: it loads to the same thing
    again.write_text(printed)
    assert load_recipe(again).cfg == expected.cfg
