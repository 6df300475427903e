"""``ccdp eval RUN --set KEY=VALUE``: a trained run evaluated under other sampling-side recipe keys, its experts as
trained; a key the experts were trained under is refused before anything is loaded or written."""

import json

import pytest

from ccdp.cli.parser import main
from ccdp.config.load import load_recipe
from ccdp.errors import CCDPError
from ccdp.evaluate.rollout import evaluate
from ccdp.evaluate.settings import check_sampling_override, with_sampling_overrides
from ccdp.policy.assembly import build_policy
from ccdp.runs.loading import TrainedRun, load_run
from tiny_runs import ROOT, tiny_reach2d

CANDIDATES = "candidates={count: 2, keep: likely, expert: graph}"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny reach2d DP run and its plain ``ccdp eval --episodes 4`` results."""
    tmp = tmp_path_factory.mktemp("eval_set")
    run = tmp / "run"
    assert main(["train", str(tiny_reach2d(tmp, "dp")), "--out", str(run)]) == 0
    assert main(["eval", str(run), "--episodes", "4", "--out", str(tmp / "plain.json")]) == 0
    return run, json.loads((tmp / "plain.json").read_text())


def eval_json(capsys, run, out, *extra):
    capsys.readouterr()
    status = main(["eval", str(run), "--out", str(out), *extra])
    _, err = capsys.readouterr()
    assert status == 0, err
    return json.loads(out.read_text())


def test_candidates_override_is_evaluated_and_recorded(trained, tmp_path, capsys):
    run, plain = trained
    recipe_before = (run / "recipe.yaml").read_text()
    out = tmp_path / "candidates.json"
    result = eval_json(capsys, run, out, "--episodes", "4", "--set", CANDIDATES)
    assert "overrides" not in plain  # a plain evaluation writes what it always wrote
    assert result["overrides"] == [CANDIDATES]
    assert result["scenarios"] == plain["scenarios"] and result["episodes"] == 4
    assert set(result) == set(plain) | {"overrides"}
    # what the library gives on the run under the same override, byte for byte
    overridden = with_sampling_overrides(load_run(run), [CANDIDATES])
    assert overridden.recipe.candidates["count"] == 2 and overridden.recipe.candidates["keep"] == "likely"
    assert build_policy(overridden).candidates is not None and build_policy(load_run(run)).candidates is None
    library = evaluate(overridden, 4, 0, progress=False) | {"overrides": [CANDIDATES]}
    assert json.loads(json.dumps(library)) == result
    assert (run / "recipe.yaml").read_text() == recipe_before  # the run itself is left as it was
    assert load_run(run).recipe.candidates is None


def test_eval_keys_change_what_they_should(trained, tmp_path, capsys):
    run, plain = trained
    result = eval_json(capsys, run, tmp_path / "short.json", "--episodes", "4",
                       "--set", "eval.max_attempts=1", "--set", "failures.delta_z=0.05")
    assert result["overrides"] == ["eval.max_attempts=1", "failures.delta_z=0.05"]
    assert plain["max_attempts"] == 3 and len(plain["success_by_attempt"]) == 3
    assert result["max_attempts"] == 1 and len(result["success_by_attempt"]) == 1
    assert all(a <= 1 for a in result["attempts"]) and result["delta_z"] == 0.05
    assert result["scenarios"] == plain["scenarios"]
    # --episodes defaults to the recipe's eval.episodes, after --set
    result = eval_json(capsys, run, tmp_path / "three.json", "--set", "eval.episodes=3")
    assert result["episodes"] == 3 and result["scenarios"] == plain["scenarios"][:3]


@pytest.mark.parametrize("item, key", [
    ("experts.policy.hidden=[16]", "experts.policy.hidden"),
    ("train.steps=10", "train.steps"),
    ("demos.episodes=3", "demos.episodes"),
    ("diffusion.steps=10", "diffusion.steps"),
    ("horizon.predict=2", "horizon.predict"),
    ("task=door_opening", "task"),
    ("seed=1", "seed"),
    ("failures.feature=final_state", "failures.feature"),
    ("selector.bins=[2,2]", "selector.bins"),
])
def test_a_training_key_is_refused_in_one_line_and_nothing_is_written(trained, tmp_path, capsys, item, key):
    run, _ = trained
    out = tmp_path / "refused.json"
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "4", "--out", str(out), "--set", CANDIDATES, "--set", item]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: --set {key}: a training key"), err
    assert "retrain with `ccdp train`" in err[0] and "Traceback" not in captured.err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_other_keys_and_bad_values_are_refused_naming_them(trained, tmp_path, capsys):
    run, _ = trained
    out = tmp_path / "refused.json"
    for item, start in [("method=other", "error: --set method: not a sampling-side key"),
                        ("graph", "error: --set graph: expected key.path=value")]:
        capsys.readouterr()
        assert main(["eval", str(run), "--episodes", "4", "--out", str(out), "--set", item]) == 2
        captured = capsys.readouterr()
        err = captured.err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(start) and "Traceback" not in captured.err, err
        assert not out.exists()


def test_a_bad_sampling_value_names_its_key(trained, tmp_path, capsys):
    run, _ = trained
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "4", "--out", str(tmp_path / "x.json"),
                 "--set", "sampler.type=bogus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sampler.type" in err[0]


def test_sampling_keys_are_accepted():
    for item in ("graph.terms[0].weight=2", "graph=policy", "candidates=null", CANDIDATES, "candidates.count=4",
                 "sampler.type=ddim", "sampler={type: ddim, steps: 5}", "failures.delta_z=0.1",
                 "failures.max_failures=4", "selector.mode=frequency", "eval.episodes=3", "eval.max_attempts=2",
                 "eval.batch_size=2", "eval={episodes: 3}"):
        check_sampling_override(item)
    for item in ("failures={delta_z: 0.1}", "selector={mode: uniform}", "quick.eval.episodes=2", "plugins=[]"):
        with pytest.raises(CCDPError, match="--set "):
            check_sampling_override(item)


def test_a_memory_size_a_set_expert_was_trained_on_is_refused(tmp_path):
    """failures.max_failures sizes a set-conditioned recovery expert's input (its ``slots``): a training key there,
    a sampling key where the memory is only the policy's."""
    recipe = load_recipe(ROOT / "recipes" / "reach2d" / "ccdp.yaml")
    recipe.save(tmp_path / "recipe.yaml")
    run = TrainedRun(tmp_path, load_recipe(tmp_path / "recipe.yaml"), experts={}, normalizers=None)
    slots = recipe.failures["max_failures"]
    with pytest.raises(CCDPError, match=r"slots: .* -> 4\); retrain with `ccdp train`"):
        with_sampling_overrides(run, ["failures.max_failures=4"])
    assert with_sampling_overrides(run, [f"failures.max_failures={slots}"]).recipe.cfg == run.recipe.cfg
    changed = with_sampling_overrides(run, ["failures.delta_z=0.2", CANDIDATES])
    assert changed.recipe.failures["delta_z"] == 0.2 and changed.recipe.candidates["count"] == 2
    assert changed.recipe.experts == run.recipe.experts
