"""Contracts of the command line: nothing on disk is lost, every number is checked, demos for a
recipe. A refused command exits 2 with one line naming the file or flag, and leaves its target byte-identical."""

import json

import pytest
import yaml

from ccdp.cli.parser import main
from ccdp.demos.dataset import load_demos

TINY = {"task": "reach2d", "seed": 0, "horizon": {"history": 0, "predict": 1, "execute": 1},
        "demos": {"episodes": 5},
        "experts": {"policy": {"type": "mlp", "conditions": ["observation"], "hidden": [16]}},
        "graph": "policy", "diffusion": {"schedule": "cosine", "steps": 10}, "sampler": {"type": "ddim", "steps": 2},
        "train": {"steps": 10, "batch_size": 16, "lr": 1e-3},
        "eval": {"episodes": 2, "max_attempts": 2, "batch_size": 2},
        "quick": {"demos": {"episodes": 3}}}


def snapshot(path):
    if path.is_file():
        return {".": path.read_bytes()}
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def refused(capsys, argv, *needles):
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "Traceback" not in err[0], (code, err)
    for needle in needles:
        assert needle in err[0], err
    return err[0]


@pytest.fixture(scope="module")
def recipe(tmp_path_factory):
    path = tmp_path_factory.mktemp("recipe") / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


@pytest.fixture(scope="module")
def trained(tmp_path_factory, recipe):
    run = tmp_path_factory.mktemp("run") / "run"
    assert main(["run", str(recipe), "--out", str(run)]) == 0
    return run


def test_demos_into_an_existing_dataset_is_refused(tmp_path, capsys):
    out = tmp_path / "demos"
    assert main(["demos", "reach2d", "--episodes", "3", "--out", str(out)]) == 0
    before = snapshot(out)
    refused(capsys, ["demos", "reach2d", "--episodes", "4", "--seed", "1", "--out", str(out)], str(out), "--overwrite")
    assert snapshot(out) == before
    assert main(["demos", "reach2d", "--episodes", "4", "--seed", "1", "--out", str(out), "--overwrite"]) == 0
    assert load_demos(out)[1]["episodes"] == 4


def test_demos_for_a_recipe(tmp_path, recipe):
    assert main(["demos", "--recipe", str(recipe), "--out", str(tmp_path / "a")]) == 0
    data, meta = load_demos(tmp_path / "a", horizon=TINY["horizon"], task="reach2d")
    assert meta["episodes"] == 5 and meta["seed"] == 0
    assert main(["demos", "--recipe", str(recipe), "--quick", "--episodes", "2", "--seed", "4",
                 "--out", str(tmp_path / "b")]) == 0
    assert load_demos(tmp_path / "b")[1]["episodes"] == 2 and load_demos(tmp_path / "b")[1]["seed"] == 4


def test_train_records_its_own_demos(tmp_path, recipe):
    run = tmp_path / "run"
    assert main(["train", str(recipe), "--out", str(run)]) == 0
    data, meta = load_demos(run / "demos", horizon=TINY["horizon"], task="reach2d")
    assert meta["episodes"] == 5 and (run / "TRAINED").exists()
    assert main(["eval", str(run), "--episodes", "2", "--out", str(run / "results.json")]) == 0  # its results: fine


def test_eval_never_writes_over_a_runs_own_files(trained, capsys):
    for target in ("recipe.yaml", "experts/policy.pt", "demos/meta.json", "normalizers.pt", "experts/new.json"):
        before = snapshot(trained)
        refused(capsys, ["eval", str(trained), "--episodes", "2", "--out", str(trained / target), "--overwrite"],
                target.split("/")[0])
        assert snapshot(trained) == before


def test_demos_never_write_into_a_runs_own_files(trained, capsys):
    before = snapshot(trained)
    refused(capsys, ["demos", "reach2d", "--episodes", "2", "--out", str(trained / "demos"), "--overwrite"], "demos")
    refused(capsys, ["demos", "reach2d", "--episodes", "2", "--out", str(trained), "--overwrite"], "is a run; ccdp writes a dataset only into")
    assert snapshot(trained) == before


def test_eval_refuses_an_existing_file_without_overwrite(trained, tmp_path, capsys):
    out = tmp_path / "r.json"
    out.write_text("{}\n")
    refused(capsys, ["eval", str(trained), "--episodes", "2", "--out", str(out)], str(out), "--overwrite")
    assert out.read_text() == "{}\n"
    assert main(["eval", str(trained), "--episodes", "2", "--out", str(out), "--overwrite"]) == 0
    assert json.loads(out.read_text())["split"] == "test"


def test_run_overwrite_replaces_the_run_whole(tmp_path, recipe, capsys):
    run = tmp_path / "run"
    assert main(["run", str(recipe), "--out", str(run)]) == 0
    (run / "experts" / "stale.pt").write_bytes(b"old expert")
    (run / "recovery").mkdir()
    (run / "recovery" / "old.json").write_text("{}")
    log_rows = len((run / "train_log.csv").read_text().splitlines())
    before = snapshot(run)
    refused(capsys, ["run", str(recipe), "--out", str(run)], str(run), "--overwrite")
    assert snapshot(run) == before
    assert main(["run", str(recipe), "--out", str(run), "--overwrite"]) == 0
    assert not (run / "experts" / "stale.pt").exists() and not (run / "recovery").exists()
    assert len((run / "train_log.csv").read_text().splitlines()) == log_rows  # not appended to
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary sibling left


def test_train_refuses_an_existing_run_and_overwrite_replaces_it(tmp_path, recipe, capsys):
    run = tmp_path / "run"
    assert main(["train", str(recipe), "--out", str(run)]) == 0
    (run / "experts" / "stale.pt").write_bytes(b"old")
    before = snapshot(run)
    refused(capsys, ["train", str(recipe), "--out", str(run)], str(run), "--resume", "--overwrite")
    assert snapshot(run) == before
    assert main(["train", str(recipe), "--out", str(run), "--overwrite"]) == 0
    assert not (run / "experts" / "stale.pt").exists()
    assert (run / "demos" / "meta.json").read_bytes() == before["demos/meta.json"]  # its demos are kept


@pytest.mark.parametrize("argv, needle", [
    (["demos", "reach2d", "--episodes", "0", "--out", "{tmp}/d"], "--episodes: must be >= 1, got 0"),
    (["demos", "reach2d", "--episodes", "x", "--out", "{tmp}/d"], "--episodes: must be an integer"),
    (["demos", "reach2d", "--episodes", "2", "--seed", "-1", "--out", "{tmp}/d"], "--seed: must be >= 0, got -1"),
    (["demos", "--out", "{tmp}/d"], "TASK or --recipe"),
    (["eval", "{run}", "--episodes", "0", "--out", "{tmp}/r.json"], "--episodes: must be >= 1"),
    (["eval", "{run}", "--episodes", "2", "--batch-size", "0", "--out", "{tmp}/r.json"], "--batch-size: must be >= 1"),
    (["eval", "{run}", "--episodes", "2", "--seed", "-3", "--out", "{tmp}/r.json"], "--seed: must be >= 0"),
    (["eval", "{run}", "--episodes", "2", "--split", "demo", "--out", "{tmp}/r.json"], "--split: must be test or val"),
    (["run", "{recipe}", "--seed", "-1", "--out", "{tmp}/r"], "--seed: must be >= 0"),
    (["reproduce", "--out", "{tmp}/p", "--train-seeds", "0,x"], "--train-seeds: must be an integer"),
    (["reproduce", "--out", "{tmp}/p", "--train-seeds", "0,-1"], "--train-seeds: must be >= 0"),
    (["reproduce", "--out", "{tmp}/p", "--train-seeds", "0,,1"], "--train-seeds: must be a comma-separated list"),
    (["reproduce", "--out", "{tmp}/p", "--train-seeds", "1,1"], "--train-seeds: lists a value twice"),
    (["reproduce", "--out", "{tmp}/p", "--seed", "-2"], "--seed: must be >= 0"),
])
def test_every_number_is_checked(argv, needle, tmp_path, trained, recipe, capsys):
    argv = [a.format(tmp=tmp_path, run=trained, recipe=recipe) for a in argv]
    refused(capsys, argv, needle)
    assert not [p for p in tmp_path.iterdir()]  # nothing was written
