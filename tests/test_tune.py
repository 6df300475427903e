"""``ccdp tune RUN --split val --trials N``: an Optuna search of a trained run's sampling side on the val split,
its tables and tuned recipe, its resume, and its refusals (exit 2, one line, nothing on disk lost)."""

import csv
import json

import pytest
import yaml

pytest.importorskip("optuna")

from ccdp.cli.parser import main  # noqa: E402
from ccdp.config.load import load_recipe  # noqa: E402
from ccdp.errors import CCDPError, RecipeError  # noqa: E402
from ccdp.evaluate.rollout import evaluate  # noqa: E402
from ccdp.evaluate.settings import with_sampling_overrides  # noqa: E402
from ccdp.runs.loading import load_run  # noqa: E402
from ccdp.tune.space import Param, default_space, parse_space  # noqa: E402
from tiny_runs import tiny_reach2d  # noqa: E402

EPISODES = 4


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A tiny reach2d CCDP run and a 3-trial study of it (4 val episodes per trial, in 2 rungs)."""
    tmp = tmp_path_factory.mktemp("tune")
    run = tmp / "run"
    assert main(["train", str(tiny_reach2d(tmp, "ccdp")), "--out", str(run)]) == 0
    out = tmp / "study"
    assert main(["tune", str(run), "--out", str(out), "--trials", "3", "--episodes", str(EPISODES),
                 "--rungs", "2"]) == 0
    return run, out


def read_trials(out):
    with (out / "trials.csv").open() as f:
        return list(csv.DictReader(f))


def test_default_space_of_a_ccdp_graph(study):
    run, _ = study
    cfg = load_run(run).recipe.cfg
    keys = [p.key for p in default_space(cfg)]
    # the state weight (1.0) and the recovery term's after_failure weight (1.0); its value 0 is left alone
    # (no δ_z: the run draws no candidates, so δ_z would move only the repeat-failure metric's radius)
    assert keys == ["graph.terms[0].weight", "graph.terms[1].weight.after_failure"]
    weight = default_space(cfg)[1]
    assert (weight.low, weight.high, weight.log) == (0.25, 4.0, True)
    adaptive = {"graph": {"base": "prior", "terms": [{"expert": "recovery", "weight": {
        "adaptive": "norm", "value": 0.0, "after_failure": 1.0, "ratio": 0.5, "cap": 8.0}}]}}
    assert [(p.key, p.low, p.high) for p in default_space(adaptive)] == [
        ("graph.terms[0].weight.after_failure", 0.25, 4.0), ("graph.terms[0].weight.ratio", 0.125, 2.0),
        ("graph.terms[0].weight.cap", 2.0, 32.0)]
    with pytest.raises(CCDPError, match="no weighted term"):
        default_space({"graph": "policy", "failures": {"delta_z": 0.3}})
    # δ_z is searched where candidates reject by it: their own radius where they set one; its range is capped
    # at 4 in [-1, 1] units, not in a learned feature's (1 = the data's boundary)
    graph = {"base": "prior", "terms": [{"expert": "recovery", "weight": 1.0}]}
    for feature, high in (("action", 4.0), ("learned", 8.0)):
        space = default_space({"graph": graph, "failures": {"feature": feature, "delta_z": 2.0},
                               "candidates": {"count": 8}})
        assert [(p.key, p.low, p.high) for p in space[1:]] == [("failures.delta_z", 0.5, high),
                                                              ("candidates.count", None, None)]
    own = default_space({"graph": graph, "failures": {"delta_z": 2.0}, "candidates": {"count": 8, "delta_z": 0.4}})
    assert (own[1].key, own[1].low, own[1].high) == ("candidates.delta_z", 0.1, 1.6)
    kept = default_space({"graph": graph, "failures": {"delta_z": 2.0}, "candidates": {"count": 8, "reject": False}})
    assert [p.key for p in kept] == ["graph.terms[0].weight", "candidates.count"]
    # the recipe's own count and step count join the default choices: the hand-set recipe is a point of the space
    odd = default_space({"graph": graph, "candidates": {"count": 6, "reject": False},
                         "sampler": {"type": "ddim", "steps": 10}})
    assert [p.choices for p in odd[1:]] == [(2, 4, 6, 8, 16), (8, 10, 16, 32)]


def test_trials_table_and_the_hand_set_trial(study):
    run, out = study
    rows = read_trials(out)
    assert [r["trial"] for r in rows] == ["0", "1", "2"]
    first = rows[0]
    assert first["hand_set"] == "True"  # trial 0 is the recipe as trained
    assert float(first["graph.terms[0].weight"]) == 1.0 and float(first["graph.terms[1].weight.after_failure"]) == 1.0
    assert len({r["graph.terms[1].weight.after_failure"] for r in rows}) == 3  # TPE moved off the hand-set point
    for r in rows:
        assert r["state"] in ("complete", "pruned")
        if r["state"] == "complete":
            assert r["episodes"] == str(EPISODES) and 0.0 <= float(r["val_success"]) <= 1.0


def test_best_trial_is_what_its_settings_give_on_val(study):
    run, out = study
    best = json.loads((out / "best.json").read_text())
    rows = {r["trial"]: r for r in read_trials(out)}
    assert best["val_success"] == max(float(r["val_success"]) for r in rows.values() if r["state"] == "complete")
    # the metric comes from the rollout: the same settings evaluated directly give the same success
    direct = evaluate(with_sampling_overrides(load_run(run), best["overrides"]), EPISODES, 0, progress=False,
                      split="val")
    assert direct["success_rate"] == best["val_success"]
    assert best["test_command"].startswith(f"ccdp eval {run} --split test")
    assert best["trials_finished"] == 3 and best["eval_minutes"] > 0


def test_tuned_recipe_is_a_delta_that_loads_as_tuned(study):
    run, out = study
    best = json.loads((out / "best.json").read_text())
    text = (out / "tuned.yaml").read_text()
    body = yaml.safe_load(text)
    assert body["extends"].endswith("ccdp.yaml") and set(body) == {"extends", "graph"}
    tuned = load_recipe(out / "tuned.yaml")
    expected = with_sampling_overrides(load_run(run), best["overrides"]).recipe
    assert tuned.cfg["graph"] == expected.cfg["graph"]
    assert tuned.cfg["experts"] == load_run(run).recipe.cfg["experts"]  # the experts as trained


def test_resume_adds_trials_and_keeps_the_finished_ones(study, tmp_path):
    run, out = study
    before = read_trials(out)
    assert main(["tune", str(run), "--out", str(out), "--trials", "4", "--episodes", str(EPISODES),
                 "--rungs", "2"]) == 0
    after = read_trials(out)
    assert after[:3] == before and len(after) == 4


def test_the_same_seed_asks_the_same_trials(study, tmp_path):
    run, out = study
    again = tmp_path / "again"
    assert main(["tune", str(run), "--out", str(again), "--trials", "3", "--episodes", str(EPISODES),
                 "--rungs", "2"]) == 0
    keys = ["graph.terms[0].weight", "graph.terms[1].weight.after_failure", "val_success"]
    assert [[r[k] for k in keys] for r in read_trials(again)] == [[r[k] for k in keys] for r in read_trials(out)[:3]]


def test_a_space_file_is_searched(study, tmp_path):
    run, _ = study
    space = tmp_path / "space.yaml"
    space.write_text("tune:\n  graph.terms[1].weight.after_failure: {choice: [0.5, 2.0]}\n"
                     "  eval.max_attempts: {int: [1, 3]}\n")
    out = tmp_path / "spaced"
    assert main(["tune", str(run), "--out", str(out), "--trials", "2", "--episodes", "2", "--space", str(space)]) == 0
    rows = read_trials(out)
    assert {r["graph.terms[1].weight.after_failure"] for r in rows} <= {"0.5", "2.0"}
    assert all(1 <= int(r["eval.max_attempts"]) <= 3 for r in rows)
    assert rows[0]["hand_set"] == "False"  # the hand-set weight 1.0 is not among the choices: no hand-set trial


def test_an_adaptive_weight_is_searched(study, tmp_path):
    run, _ = study
    space = tmp_path / "space.yaml"  # ratio and cap are only keys of the weight once adaptive: norm is set
    space.write_text("graph.terms[1].weight.adaptive: {choice: [norm]}\n"
                     "graph.terms[1].weight.ratio: {float: [0.25, 4.0], log: true}\n"
                     "graph.terms[1].weight.cap: {float: [1.0, 8.0]}\n")
    out = tmp_path / "adaptive"
    assert main(["tune", str(run), "--out", str(out), "--trials", "2", "--episodes", "2", "--space", str(space)]) == 0
    rows = read_trials(out)
    assert {r["graph.terms[1].weight.adaptive"] for r in rows} == {"norm"}
    assert all(0.25 <= float(r["graph.terms[1].weight.ratio"]) <= 4.0 for r in rows)
    tuned = load_recipe(out / "tuned.yaml").cfg["graph"]["terms"][1]["weight"]
    assert tuned["adaptive"] == "norm" and tuned["after_failure"] == 1.0 and 1.0 <= tuned["cap"] <= 8.0


def one_error(capsys, argv):
    capsys.readouterr()
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize("space, words", [
    ("experts.prior.hidden: {choice: [[8], [16]]}", ["space.yaml", "tune.experts.prior.hidden", "training key"]),
    ("failures.delta_z: {float: [0.5, 0.1]}", ["space.yaml", "tune.failures.delta_z.float", "low <= high"]),
    ("failures.delta_z: {float: [0.0, 0.5], log: true}", ["tune.failures.delta_z.float", "low > 0"]),
    ("failures.delta_z: [0.1, 0.2]", ["tune.failures.delta_z", "must be one of"]),
    ("sampler.steps: {choice: [8, 16]}", ["sampler.steps = 8", "not a setting the run accepts", "ddpm"]),
    ("candidates.count: {int: [0, 4]}", ["candidates.count = 0", "must be >= 1"]),
    ("graph.terms[1].weight.adaptive: {choice: [norm]}\ngraph.terms[1].weight.cap: {float: [-1.0, 4.0]}",
     ["graph.terms[1].weight.cap = -1.0", "must be >= 0"]),
    ("failures.delta_z: {float: [0.1, 0.2]", ["space.yaml", "not a YAML search space"]),
])
def test_a_bad_space_is_refused_in_one_line(study, tmp_path, capsys, space, words):
    run, _ = study
    path = tmp_path / "space.yaml"
    path.write_text(space + "\n")
    out = tmp_path / "bad"
    err = one_error(capsys, ["tune", str(run), "--out", str(out), "--trials", "1", "--episodes", "2",
                             "--space", str(path)])
    for word in words:
        assert word in err
    assert not (out / "study.db").exists()


def test_bad_runs_splits_and_folders_are_refused(study, tmp_path, capsys):
    run, out = study
    err = one_error(capsys, ["tune", str(run), "--out", str(tmp_path / "t"), "--split", "test"])
    assert "--split" in err and "val" in err
    err = one_error(capsys, ["tune", str(tmp_path), "--out", str(tmp_path / "t")])
    assert "not a ccdp run directory" in err
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    err = one_error(capsys, ["tune", str(run), "--out", str(mine)])
    assert "did not write" in err and (mine / "notes.txt").read_text() == "keep me"
    err = one_error(capsys, ["tune", str(run), "--out", str(run / "tuning")])
    assert "inside the run" in err
    before = (out / "trials.csv").read_text()
    err = one_error(capsys, ["tune", str(run), "--out", str(out), "--episodes", "3"])
    assert "another episodes" in err and (out / "trials.csv").read_text() == before
    err = one_error(capsys, ["tune", str(run), "--out", str(tmp_path / "t"), "--trials", "0"])
    assert "--trials" in err


def test_parse_space_kinds():
    params = parse_space({"sampler.steps": {"choice": [8, 16]}, "candidates.count": {"int": [2, 16], "log": True},
                          "failures.delta_z": {"float": [0.1, 0.4]}})
    assert params == [Param("sampler.steps", "choice", choices=(8, 16)),
                      Param("candidates.count", "int", low=2, high=16, log=True),
                      Param("failures.delta_z", "float", low=0.1, high=0.4)]
    with pytest.raises(RecipeError, match="exactly one of"):
        parse_space({"failures.delta_z": {"float": [0.1, 0.4], "choice": [1]}})
    with pytest.raises(RecipeError, match="non-empty mapping"):
        parse_space({})


def test_a_recipe_tune_section_is_checked_and_kept(tmp_path):
    path = tiny_reach2d(tmp_path, "ccdp")
    cfg = yaml.safe_load(path.read_text())
    cfg["tune"] = {"failures.delta_z": {"float": [0.1, 0.5]}}
    path.write_text(yaml.safe_dump(cfg))
    assert load_recipe(path).cfg["tune"] == {"failures.delta_z": {"float": [0.1, 0.5]}}
    cfg["tune"] = {"failures.delta_z": 0.3}
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(RecipeError, match="tune.failures.delta_z"):
        load_recipe(path)


def test_the_readme_tune_command_and_space(study, tmp_path):
    """The README's ``ccdp tune`` line and its ``tune:`` space, as written (the run, the folder and a smaller
    budget swapped in: argparse keeps the last --trials / --episodes)."""
    import re
    import shlex

    from tiny_runs import ROOT

    text = (ROOT / "README.md").read_text()
    section = text.split("## Tuning the sampling side", 1)[1].split("\n## ", 1)[0]
    line = next(line for line in section.splitlines() if line.startswith("ccdp tune "))
    space = re.search(r"```yaml\n(tune:\n.*?)```", section, re.S).group(1)
    (tmp_path / "space.yaml").write_text(space)
    run, _ = study
    argv = shlex.split(line)[1:]
    argv[argv.index("runs/reach2d_ccdp")] = str(run)
    argv[argv.index("--out") + 1] = str(tmp_path / "readme")
    assert argv[:3] == ["tune", str(run), "--split"]
    assert main([*argv, "--trials", "2", "--episodes", "2", "--space", str(tmp_path / "space.yaml")]) == 0
    rows = read_trials(tmp_path / "readme")
    assert [r["trial"] for r in rows] == ["0", "1"]
    assert set(rows[0]) >= {"graph.terms[1].weight.after_failure", "candidates.count", "sampler"}


def test_a_reproduced_runs_training_seed_goes_into_the_delta(tmp_path):
    """A run trained with train.seed on top of its recipe file (as ``ccdp reproduce --train-seeds`` trains it):
    the tuned recipe extends that file and gives the seed, so it trains the very experts that were tuned."""
    recipe = tiny_reach2d(tmp_path, "ccdp")
    run, out = tmp_path / "run", tmp_path / "study"
    assert main(["train", str(recipe), "--out", str(run), "--set", "train.seed=3"]) == 0
    assert main(["tune", str(run), "--out", str(out), "--trials", "1", "--episodes", "2"]) == 0
    body = yaml.safe_load((out / "tuned.yaml").read_text())
    assert body["extends"] == "../ccdp.yaml" and body["train"] == {"seed": 3}
    assert load_recipe(out / "tuned.yaml").cfg["experts"] == load_run(run).recipe.cfg["experts"]
