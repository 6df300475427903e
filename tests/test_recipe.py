"""Recipes: loading, defaults, overrides, ``quick``, plugins, and the bad-recipe corpus through the CLI.

Every file in ``tests/recipes_bad/`` starts with ``# expect: <key path>``: ``ccdp recipe check FILE``
must exit 2 with one line on stderr naming the file and that key path, and no traceback. The whole
corpus runs through ``ccdp.cli.main`` in this process (fast); a sample of it, and a good recipe, also
run through ``python -m ccdp`` in subprocesses, so the real entry point is held to the same rule.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import importlib.util

import pytest

import shipped
import torch
from tensordict import TensorDict

from ccdp.cli.parser import main
from ccdp.errors import RecipeError
from ccdp.config.schema import Horizon
from ccdp.config.load import load_recipe

HERE = Path(__file__).resolve().parent
BAD = sorted((HERE / "recipes_bad").glob("*.yaml"))
GOOD = HERE / "recipes_good"
CCDP_FORMULA = "ε = prior + 1.0·(state − prior) + Σ_failures 2.0·(recovery − prior)"
SUBPROCESS_SAMPLE = ("yaml_syntax_error", "nan_weight")  # a parse error, a graph error


def expected_key(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name} must start with '# expect: <key path>'"
    return first.removeprefix("# expect: ").strip()


def cli(*args: str, cwd: Path = HERE) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ccdp", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, encoding="utf-8")


def test_corpus_is_large_enough():
    assert len(BAD) >= 12


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.stem)
def test_bad_recipe_exits_2_with_one_line_naming_file_and_key(path, capsys):
    status = main(["recipe", "check", str(path)])
    out, err = capsys.readouterr()
    assert status == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {path}: "), lines[0]
    assert f": {expected_key(path)}: " in lines[0], lines[0]
    assert "Traceback" not in err and out == ""


@pytest.fixture(scope="module")
def entry_point():
    """``python -m ccdp`` runs, started together (in parallel) and collected: name -> (status, stdout, stderr)."""
    commands = {path.stem: ("recipe", "check", str(path.relative_to(HERE)))
                for path in BAD if path.stem in SUBPROCESS_SAMPLE}
    commands["good"] = ("recipe", "check", "recipes_good/ccdp.yaml", "--quick")
    commands["no_plugin"] = ("recipe", "check", "recipes_good/plugin.yaml", "--set", "plugins=[]")
    runs = {name: cli(*args) for name, args in commands.items()}
    results = {}
    for name, run in runs.items():
        out, err = run.communicate(timeout=120)
        results[name] = (run.returncode, out, err)
    return results


@pytest.mark.parametrize("stem", SUBPROCESS_SAMPLE)
def test_bad_recipe_through_python_m_ccdp(entry_point, stem):
    status, out, err = entry_point[stem]
    path = HERE / "recipes_bad" / f"{stem}.yaml"
    assert status == 2, err
    assert "Traceback" not in err and out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: recipes_bad/{stem}.yaml: {expected_key(path)}: "), lines[0]


def test_recipe_check_prints_formula_and_exits_0(entry_point):
    status, out, err = entry_point["good"]
    assert status == 0, err
    assert CCDP_FORMULA in out
    assert "history=0 predict=1 execute=1" in out
    assert "recovery  mlp  conditions=[failure[2]]" in out


def test_plugin_type_is_unknown_without_the_plugin(entry_point):
    """In a fresh process, without its plugin, the recipe's expert type does not exist."""
    status, out, err = entry_point["no_plugin"]
    assert status == 2, err
    assert err.startswith("error: recipes_good/plugin.yaml: experts.linear.type: unknown expert type 'linear_test'")


def test_ccdp_recipe_loads_with_defaults():
    recipe = load_recipe(GOOD / "ccdp.yaml")
    assert recipe.source == str(GOOD / "ccdp.yaml")
    assert recipe.task == "reach2d"
    assert recipe.horizon == Horizon(history=0, predict=1, execute=1)
    assert recipe.action_shape == (1, 2)
    # reach2d: observation = position (2); z = the action (L * d_a = 2); no region without a selector
    # failure_set / failure_set_mask: the whole memory (max_failures 32 slots of z), for a set-conditioned expert
    assert recipe.condition_shapes() == {"observation": (2,), "failure": (2,), "failure_set": (64,),
                                         "failure_set_mask": (32,)}
    assert recipe.formula() == CCDP_FORMULA
    assert recipe.method == "ccdp"  # default: the file's stem
    assert recipe.train == {"epochs": 5, "steps": None, "batch_size": 1024, "lr": 1.0e-4, "weight_decay": 1.0e-6,
                            "ema": 0.995, "seed": None}
    assert recipe.eval == {"episodes": 10, "max_attempts": 3, "batch_size": 100}  # max_attempts: task budget
    assert recipe.failures == {"feature": "action", "max_failures": 32, "delta_z": 0.3}
    assert recipe.sampler == {"type": "ddim", "clip_x0": 1.0, "steps": 5}
    assert recipe.diffusion == {"schedule": "cosine", "steps": 100}
    assert recipe.selector is None
    assert recipe.expert_data("prior") == [{"source": "demos"}]
    assert recipe.expert_data("recovery") == [{
        "source": "recovery", "delta_z": 0.3, "delta_x": 0.05, "states": 50, "actions_per_state": 8,
        "w_s": 0.8, "state_noise": 0.01, "mode": "far", "feature": "action", "prior": "prior", "state": "state"}]
    assert set(recipe.networks()) == {"prior", "state", "recovery"}
    assert recipe.cfg["quick"] == {"train": {"epochs": 1, "batch_size": 64}, "eval": {"episodes": 4}}


def test_shared_network_views_and_interpolation():
    recipe = load_recipe(GOOD / "shared.yaml")
    assert list(recipe.networks()) == ["net"]
    assert [recipe.network_of(e) for e in ("prior", "state", "recovery")] == ["net"] * 3
    assert recipe.experts["prior"] == {"from": "net", "conditions": []}
    demos, recovery = recipe.expert_data("net")
    assert demos == {"source": "demos"}
    assert (recovery["prior"], recovery["state"]) == ("prior", "state")  # views of the same net: allowed
    assert recipe.eval["episodes"] == 3  # ${train.epochs}
    assert recipe.expert_train("net")["lr"] == 3.0e-4
    assert recipe.horizon.as_dict() == {"history": 0, "predict": 1, "execute": 1}


def test_dp_star_selector_uses_mode_labels():
    recipe = load_recipe(GOOD / "dp_star.yaml")
    assert recipe.selector == {"type": "region", "regions": "labels", "bins": [4, 4], "mode": "frequency"}
    assert recipe.condition_shapes()["region"] == (4,)  # reach2d has K = 4 goals as mode labels
    assert recipe.formula() == "ε = policy"
    region_failures = load_recipe(GOOD / "dp_star.yaml", overrides=["failures.feature=region"])
    assert region_failures.condition_shapes()["failure"] == (4,)  # a DP* failure is its region label
    grid = load_recipe(GOOD / "dp_star.yaml", overrides=["selector.regions=grid", "selector.bins=[3,2]"])
    assert grid.condition_shapes()["region"] == (6,)


@pytest.mark.parametrize("path", shipped.method_recipes())
@pytest.mark.parametrize("quick", [False, True], ids=["full", "quick"])
def test_shipped_recipes_are_valid(path, quick):
    recipe = load_recipe(path, quick=quick)
    assert recipe.task == path.parent.name
    assert recipe.formula().startswith("ε = ")


def test_set_overrides_change_values():
    recipe = load_recipe(GOOD / "ccdp.yaml", overrides=[
        "train.epochs=7", "graph.terms.1.weight=3.5", "experts.recovery.data.delta_z=0.5", "seed=11"])
    assert recipe.train["epochs"] == 7
    assert recipe.seed == 11
    assert recipe.expert_data("recovery")[0]["delta_z"] == 0.5
    assert recipe.formula() == CCDP_FORMULA.replace("2.0·", "3.5·")
    shared = load_recipe(GOOD / "shared.yaml", overrides=["experts.net.data[1].delta_z=0.7"])
    assert shared.expert_data("net")[1]["delta_z"] == 0.7


@pytest.mark.parametrize("item, key", [
    ("train.epochs", "--set train.epochs"),  # no '='
    ("train..epochs=3", "--set train..epochs=3"),
    ("graph.terms.9.weight=1.0", "--set graph.terms.9.weight=1.0"),  # no such list item
    ("train.epochs=[1", "--set train.epochs=[1"),  # malformed value
    ("train.epochs=0", "train.epochs"),  # well formed, invalid value
    ("train.epochs=true", "train.epochs"),
    ("experts.prior.condition_dropout=.inf", "experts.prior.condition_dropout"),
    ("trian.epochs=3", "trian"),
])
def test_bad_override_names_it(item, key):
    with pytest.raises(RecipeError) as info:
        load_recipe(GOOD / "ccdp.yaml", overrides=[item])
    assert info.value.key == key
    assert info.value.source == str(GOOD / "ccdp.yaml")


def test_quick_merge_then_overrides():
    quick = load_recipe(GOOD / "ccdp.yaml", quick=True)
    assert quick.train["epochs"] == 1 and quick.train["batch_size"] == 64
    assert quick.eval["episodes"] == 4
    assert quick.train["lr"] == 1.0e-4  # untouched by quick
    assert "quick" not in quick.cfg  # applied once; a saved resolved recipe does not apply it again
    both = load_recipe(GOOD / "ccdp.yaml", overrides=["train.epochs=2"], quick=True)
    assert both.train["epochs"] == 2 and both.train["batch_size"] == 64
    full = load_recipe(GOOD / "ccdp.yaml")
    assert full.train["epochs"] == 5 and full.eval["episodes"] == 10


def test_mapping_source_and_save_round_trip(tmp_path):
    spec = {"task": "reach2d", "experts": {"policy": {"type": "mlp", "conditions": ["observation"]}},
            "graph": "policy", "horizon": {"predict": 3, "execute": 2}}
    recipe = load_recipe(spec)
    assert recipe.source is None
    assert recipe.horizon == Horizon(history=0, predict=3, execute=2)
    assert recipe.action_shape == (3, 2)
    assert recipe.condition_shapes()["failure"] == (6,)  # z = the action chunk: L * d_a
    path = tmp_path / "resolved.yaml"
    recipe.save(path)
    again = load_recipe(path)
    assert again.cfg == recipe.cfg
    assert [p.name for p in tmp_path.iterdir()] == ["resolved.yaml"]  # no temporary file left


@pytest.mark.parametrize("spec, key, words", [
    ({"task": "reach2d", "experts": {}, "graph": "p"}, "experts", "at least one"),
    ({"task": "reach2d", "experts": {"p": {"type": "mlp", "condition_dropout": 1.0}}, "graph": "p"},
     "experts.p.condition_dropout", "< 1"),
    ({"task": "reach2d", "seed": True, "experts": {"p": {"type": "mlp"}}, "graph": "p"}, "seed", "integer"),
    ({"task": "reach2d", "experts": {"p": {"type": "mlp", "conditions": ["observation", "observation"]}},
      "graph": "p"}, "experts.p.conditions[1]", "twice"),
    ({"task": "reach2d", "experts": {"p": {"type": "mlp", "from": "q"}}, "graph": "p"}, "experts.p", "not both"),
    ({"task": "reach2d", "experts": {"p": {"type": "mlp", "train": {"epoch": 3}}}, "graph": "p"},
     "experts.p.train.epoch", "unknown option"),
    ({"task": "reach2d", "experts": {"p": {"type": "mlp"}}, "graph": "p", "eval": {"episodes": 2.5}},
     "eval.episodes", "integer"),
    ({"task": "reach2d", "experts": {"p": {"type": "mlp"}}, "graph": "p", "selector": {"regions": "labels"}},
     "selector", "region"),
    ({"task": "reach2d", "experts": {"p": {"type": "mlp"}, "r": {"type": "mlp", "conditions": ["failure"], "data": [
        {"source": "demos"}, {"source": "recovery", "prior": "p", "state": "p", "sampler": {"type": "ddim", "steps": 0}}]}},
      "graph": "p"}, "experts.r.data[1].sampler.steps", "integer"),
    ({"task": "reach2d", "method": 3, "experts": {"p": {"type": "mlp"}}, "graph": "p"}, "method", "string"),
])
def test_more_validation_rules(spec, key, words):
    with pytest.raises(RecipeError) as info:
        load_recipe(spec)
    assert info.value.key == key
    assert words in info.value.message


@pytest.mark.parametrize("text, key, words", [
    ("- task: reach2d\n", None, "must be a mapping"),
    ("task: reach2d\ntask: reach2d\n", "line 2", "duplicate key"),
    ("task: reach2d\nexperts: {p: {type: mlp}}\ngraph: p\neval: {episodes: \"${train.nope}\"}\n",
     "eval.episodes", "not found"),
    ("task: reach2d\nexperts: {p: {type: mlp}}\ngraph: p\nseed: ???\n", "seed", "Missing mandatory value"),
    ("task: reach2d\nexperts: {p: {type: mlp}, v: {from: p, hidden: [3]}}\ngraph: p\n",
     "experts.v.hidden", "only 'from' and 'conditions'"),
])
def test_file_level_errors(tmp_path, text, key, words):
    path = tmp_path / "recipe.yaml"
    path.write_text(text)
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert (info.value.source, info.value.key) == (str(path), key)
    assert words in info.value.message


def test_recovery_data_cycle_between_networks():
    net = {"type": "mlp", "conditions": ["failure"], "hidden": [8]}
    spec = {"task": "reach2d", "graph": {"base": "a", "terms": ["b"]}, "experts": {
        "a": {**net, "data": {"source": "recovery", "prior": "b", "state": "b"}},
        "b": {**net, "data": {"source": "recovery", "prior": "a", "state": "a"}}}}
    with pytest.raises(RecipeError, match="cycle in recovery data: a -> b -> a"):
        load_recipe(spec)


def test_missing_file_and_usage_errors(tmp_path, capsys):
    missing = tmp_path / "nope.yaml"
    assert main(["recipe", "check", str(missing)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {missing}: no such recipe file"
    assert main(["recipe", "check"]) == 2  # argparse: missing RECIPE
    assert main(["train", "x.yaml"]) == 2  # argparse: --out is required
    assert main(["recipe", "check", "--help"]) == 0
    assert "--set KEY=VALUE" in capsys.readouterr().out


def test_keyboard_interrupt_exits_130(monkeypatch, capsys):
    import ccdp.config.load

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ccdp.config.load, "load_recipe", interrupted)
    assert main(["recipe", "check", str(GOOD / "ccdp.yaml")]) == 130


def test_tasks_lists_tasks_and_expert_types(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    (reach2d,) = [line.split() for line in out.splitlines() if line.split()[:1] == ["reach2d"]]
    assert reach2d[1:8] == ["action", "dim", "2", "budget", "3", "key", "features:"]
    assert {"action[2],", "final_state[2],"} <= set(reach2d[8:])
    assert "  mlp" in out.splitlines()
    (push,) = [line.split() for line in out.splitlines() if line.split()[:1] == ["metaworld_push"]]
    assert push[1:3] == (["needs", "the"] if importlib.util.find_spec("metaworld") is None else ["action", "dim"])


def test_plugin_registers_expert_type_that_samples():
    """plugins: [plugin_expert_mod] is imported by the recipe; its type builds, composes and samples."""
    from ccdp.composers import compose
    from ccdp.diffusion import DDIMSampler, build_sampler, build_schedule
    from ccdp.experts import build_experts

    sys.modules.pop("plugin_expert_mod", None)
    recipe = load_recipe(GOOD / "plugin.yaml")
    plugin = sys.modules["plugin_expert_mod"]  # imported by load_recipe, nothing else
    builds = plugin.BUILDS
    assert recipe.experts["linear"]["type"] == "linear_test"
    assert recipe.formula() == "ε = prior + 1.5·(linear − prior)"

    torch.manual_seed(0)
    experts = build_experts(recipe.experts, action_shape=recipe.action_shape,
                            condition_shapes=recipe.condition_shapes())
    assert plugin.BUILDS == builds + 1
    assert isinstance(experts["linear"].net, plugin.LinearDenoiser)
    eps = compose(recipe.graph, experts)
    sampler = build_sampler(recipe.sampler, build_schedule(recipe.diffusion))
    assert isinstance(sampler, DDIMSampler)
    td = TensorDict({"observation": torch.randn(5, 2)}, batch_size=[5])
    actions = sampler.sample(eps, td, recipe.action_shape, generator=torch.Generator().manual_seed(0))
    assert actions.shape == (5, 1, 2)
    assert torch.isfinite(actions).all()
    assert actions.abs().max() <= 1.0 + 1e-6  # x0 clipping at 1.0 (the sampler default)
    # the plugin expert's contribution matters: dropping its term changes the sample
    alone = compose(recipe.graph["base"], experts)
    other = sampler.sample(alone, td.clone(), recipe.action_shape, generator=torch.Generator().manual_seed(0))
    assert not torch.allclose(actions, other)
