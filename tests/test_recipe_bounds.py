"""Bounds of a recipe, refused before any work: task arguments against the task's declared options, every count
and size against a cap or this machine's memory, seeds below 2**63; and a damaged ``timings.json`` under
``ccdp reproduce``. Each case runs the command as a user would: exit 2, one line on stderr naming the file and
the key, no traceback, nothing written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from ccdp.cli.parser import main

HERE = Path(__file__).parent
GOOD = HERE / "recipes_good" / "ccdp.yaml"  # reach2d, tiny sizes
BAD = HERE / "recipes_bad"
RECIPES = HERE.parent / "recipes"


def listing(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def check_refused(capsys, folder: Path, argv: list[str], where: str, key: str | None) -> str:
    before = listing(folder)
    status = main(argv)
    out, err = capsys.readouterr()
    assert status == 2, err
    assert "Traceback" not in err and out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {where}: "), lines[0]
    if key is not None:
        assert f": {key}: " in lines[0], lines[0]
    assert listing(folder) == before  # nothing written, nothing changed
    return lines[0]


@pytest.mark.parametrize("overrides, key, words", [
    (["task_args.foo=1"], "task_args.foo", "unknown task argument for reach2d (known: blocking)"),
    (["task_args.blocking=1"], "task_args.blocking", "must be true or false, got 1"),
    (["task_args.blocking=maybe"], "task_args.blocking", "must be true or false"),
    (["eval.max_attempts=100000000"], "eval.max_attempts", "must be <= 10000"),
    (["eval.episodes=1000000000000"], "eval.episodes", "must be <= 1000000"),
    (["eval.batch_size=100000000"], "eval.batch_size", "must be <= 1048576"),
    (["candidates.count=100000000"], "candidates.count", "must be <= 65536"),
    # each factor within its cap, their product beyond the machine: the sampler's noise, estimated
    (["candidates={count: 65536, reject: false}", "eval.batch_size=1048576"], "eval.batch_size",
     "too large for this machine"),
    (["experts.prior.hidden=[32,10000000]"], "experts.prior.hidden[1]", "must be <= 1048576"),
    # each width within the cap, the network beyond the machine: its parameters, estimated on the meta device
    (["experts.prior.hidden=[1048576,1048576]"], "experts.prior.hidden", "too large for this machine"),
    (["experts.prior.time_embed=100000000"], "experts.prior.time_embed", "must be <= 1048576"),
    (["experts.recovery.data.states=1000000", "experts.recovery.data.actions_per_state=65536"],
     "experts.recovery.data.states", "too large for this machine"),
    (["failures.max_failures=100000000"], "failures.max_failures", "must be <= 65536"),
    (["train.batch_size=100000000"], "train.batch_size", "must be <= 1048576"),
    (["diffusion.steps=100000000000"], "diffusion.steps", "must be <= 100000"),
    (["seed=1180591620717411303424"], "seed", "must be < 2**63"),  # 2**70
    (["seed=9223372036854775808"], "seed", "must be < 2**63"),  # 2**63
    (["train.seed=1180591620717411303424"], "train.seed", "must be < 2**63"),
    (["seed=-1"], "seed", "must be >= 0"),
    (["sampler={type: dpm_solver, steps: 1}"], "sampler.steps", "fewer than the solver's order (2)"),
    (["sampler={type: dpm_solver, steps: 8, corrector: {type: smc}}"], "sampler.corrector",
     "DPM-Solver++ without sde is deterministic"),
    (["sampler={type: dpm_solver, sde: 1}"], "sampler.sde", "must be true or false"),
])
def test_recipe_check_refuses(tmp_path, capsys, overrides, key, words):
    recipe = tmp_path / "recipe.yaml"
    shutil.copy(GOOD, recipe)
    argv = ["recipe", "check", str(recipe)]
    for item in overrides:
        argv += ["--set", item]
    line = check_refused(capsys, tmp_path, argv, str(recipe), key)
    assert words in line, line


@pytest.mark.parametrize("stem, words", [
    ("task_arg_unknown", "unknown task argument for reach2d (known: blocking)"),
    ("task_arg_out_of_range", "must be <= 12, got 13"),
    ("huge_max_attempts", "must be <= 10000"),
    ("huge_smc_particles", "must be <= 65536"),
    ("huge_hidden_width", "must be <= 1048576"),
    ("seed_beyond_63_bits", "must be < 2**63"),
])
def test_bad_fixture_refused(tmp_path, capsys, stem, words):
    recipe = tmp_path / f"{stem}.yaml"
    shutil.copy(BAD / f"{stem}.yaml", recipe)
    key = (BAD / f"{stem}.yaml").read_text().splitlines()[0].removeprefix("# expect: ").strip()
    line = check_refused(capsys, tmp_path, ["recipe", "check", str(recipe)], str(recipe), key)
    assert words in line, line


def test_task_argument_wrong_type_for_an_int_option(tmp_path, capsys):
    recipe = tmp_path / "packing.yaml"
    shutil.copy(BAD / "task_arg_out_of_range.yaml", recipe)
    line = check_refused(capsys, tmp_path, ["recipe", "check", str(recipe), "--set", "task_args.objects=2.5"],
                         str(recipe), "task_args.objects")
    assert "must be an integer, got 2.5" in line


def test_declared_task_arguments_and_bounds_in_range_pass(capsys):
    assert main(["recipe", "check", str(GOOD), "--set", "task_args.blocking=false", "--set", "seed=9223372036854775807",
                 "--set", "eval.max_attempts=10000"]) == 0
    assert "ok" in capsys.readouterr().out


def test_task_options_are_declared_by_the_tasks():
    from ccdp.tasks import registered_tasks, task_info

    options = {task: task_info(task).options for task in registered_tasks()}
    assert options["reach2d"] == {"blocking": (bool, None, None)}
    assert options["object_packing"] == {"objects": (int, 1, 12)}
    assert all(not options[t] for t in ("bartender", "button_pressing", "door_opening", "object_manipulation"))


# ------------------------------------------------------------------ timings.json
@pytest.mark.parametrize("content, words", [
    ("[1, 2]\n", "top level: must be an object"),
    ("3\n", "top level: must be an object"),
    ('{"reach2d": [1]}\n', "reach2d: must be an object"),
    ('{"reach2d": {"demos": {"wall_s": "x", "cpu_s": 1}}}\n', "reach2d.demos.wall_s: must be a number of seconds"),
    ('{"reach2d": {"bake": {"wall_s": 1, "cpu_s": 1}}}\n', "reach2d.bake: unknown stage"),
    ('{"reach2d": {"demos": 5}}\n', "reach2d.demos: must be an object with wall_s and cpu_s"),
    ('{"reach2d": \n', "not valid JSON"),
])
def test_reproduce_refuses_a_damaged_timings_file(tmp_path, capsys, content, words):
    out = tmp_path / "out"
    out.mkdir()
    (out / "timings.json").write_text(content)
    argv = ["reproduce", "--out", str(out), "--recipes", str(RECIPES), "--tasks", "reach2d", "--methods", "dp",
            "--quick", "--jobs", "1"]
    line = check_refused(capsys, tmp_path, argv, str(out / "timings.json"), None)
    assert words in line, line
    assert (out / "timings.json").read_text() == content


def test_timings_reader_reads_a_valid_file(tmp_path):
    from ccdp.reproduce.stage_times import StageTimes, read_timings

    stored = {"reach2d": {"demos": {"wall_s": 1.5, "cpu_s": 2}}, "reach2d/dp": {"train": {"wall_s": 0, "cpu_s": 0}}}
    (tmp_path / "timings.json").write_text(json.dumps(stored))
    assert read_timings(tmp_path / "timings.json") == stored
    assert read_timings(tmp_path / "missing.json") == {}
    assert StageTimes(tmp_path).stored == stored


def test_reproduce_overwrite_with_a_damaged_timings_file_removes_nothing(tmp_path, capsys):
    """--overwrite would remove the selected runs: a damaged timings.json is refused before that."""
    out = tmp_path / "out"
    run = out / "reach2d" / "dp" / "seed0"
    run.mkdir(parents=True)
    (run / "results.json").write_text("{}\n")
    (out / "timings.json").write_text("[1, 2]\n")
    argv = ["reproduce", "--out", str(out), "--recipes", str(RECIPES), "--tasks", "reach2d", "--methods", "dp",
            "--quick", "--jobs", "1", "--overwrite"]
    check_refused(capsys, tmp_path, argv, str(out / "timings.json"), None)
    assert (run / "results.json").read_text() == "{}\n"


@pytest.mark.parametrize("argv, flag", [
    (["demos", "reach2d", "--episodes", "2", "--seed", str(2**63)], "--seed"),
    (["reproduce", "--quick", "--tasks", "reach2d", "--train-seeds", f"0,{2**70}"], "--train-seeds"),
])
def test_command_line_seeds_are_bounded_as_recipe_seeds(tmp_path, capsys, argv, flag):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {flag}: must be <= {2**63 - 1}") and "Traceback" not in err[0]
    assert not out.exists()
