"""Every command checks what it will write before any work, and never loses what is on disk.

Each case runs the command as a user types it (``main([...])``, the ``ccdp`` entry point) and asserts exit
status 2, one line on stderr that names the path, no traceback, and a snapshot of the disk before and after
that shows nothing lost or changed. ``RO`` is a folder that cannot be written even by root (``chattr +i``;
``chmod 555`` where the tests do not run as root).
"""

import contextlib
import csv
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from ccdp.cli.parser import main
from ccdp.errors import PolicyInputError
from ccdp.util.locks import exclusive

ROOT = Path(__file__).resolve().parents[1]
DP = str(ROOT / "recipes" / "reach2d" / "dp.yaml")
CCDP = str(ROOT / "recipes" / "reach2d" / "ccdp.yaml")
SMALL = ["--set", "train.steps=20", "--set", "demos.episodes=12"]


def snapshot(root: Path) -> dict:
    """Every file under ``root`` with its bytes, and every folder."""
    out = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        out[rel] = path.read_bytes() if path.is_file() and not path.is_symlink() else "<dir or link>"
    return out


def refused(capsys, *args, names: str) -> str:
    """Run ``ccdp ARGS``: exit 2 and one line on stderr naming ``names``, no traceback; returns the line."""
    assert main([str(a) for a in args]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and "Traceback" not in err, err
    assert names in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def read_only(tmp_path):
    """A folder nothing can be written into, not even by root."""
    folder = tmp_path / "RO"
    folder.mkdir()
    (folder / "kept.txt").write_text("kept\n")
    if os.geteuid() == 0:
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(folder)]).returncode != 0:
            pytest.skip("chattr +i is not available on this filesystem")
    else:
        folder.chmod(0o555)
    yield folder
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", str(folder)])
    else:
        folder.chmod(0o755)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A small trained DP run of reach2d, copied by the tests that need one."""
    run = tmp_path_factory.mktemp("trained") / "run"
    assert main(["train", DP, "--out", str(run), *SMALL]) == 0
    return run


@pytest.fixture
def run_copy(trained, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    return run


# ------------------------------------------------------------------ an output place that cannot be written
@pytest.mark.parametrize("command", [
    ["demos", "reach2d", "--episodes", "5", "--out", "{RO}/d"],
    ["train", DP, "--out", "{RO}/run", *SMALL],
    ["run", DP, "--out", "{RO}/run2", *SMALL],
    ["render", "reach2d", "--out", "{RO}/x.png"],
])
def test_a_folder_that_cannot_be_written_is_refused_before_any_work(read_only, tmp_path, capsys, command):
    before = snapshot(tmp_path)
    refused(capsys, *[c.replace("{RO}", str(read_only)) for c in command], names=str(read_only))
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("flags", [["--out", "{RO}/a.json"], ["--out", "{ev}/a.json", "--video", "{RO}/v.mp4"]])
def test_eval_into_a_read_only_place_is_refused_before_the_evaluation(read_only, run_copy, tmp_path, capsys, flags):
    before = snapshot(tmp_path)
    flags = [f.replace("{RO}", str(read_only)).replace("{ev}", str(tmp_path / "ev")) for f in flags]
    refused(capsys, "eval", run_copy, "--episodes", "2", *flags, names=str(read_only))
    assert snapshot(tmp_path) == before  # no results JSON either: the video place was checked first


def test_plot_train_into_a_read_only_place_is_refused(read_only, run_copy, tmp_path, capsys):
    before = snapshot(tmp_path)
    refused(capsys, "plot-train", run_copy, "--out", read_only / "x.png", names=str(read_only))
    assert snapshot(tmp_path) == before


# ------------------------------------------------------------------ an output of the wrong kind
def test_outputs_of_the_wrong_kind_are_refused(run_copy, tmp_path, capsys):
    folder = tmp_path / "pictures"
    folder.mkdir()
    recipe = tmp_path / "dp.yaml"
    shutil.copyfile(DP, recipe)
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "results.md").mkdir()
    before = snapshot(tmp_path)
    assert "is a folder; give a FILE.png" in refused(capsys, "render", "reach2d", "--out", folder, names=str(folder))
    assert "is a file" in refused(capsys, "reproduce", "--out", recipe, "--tasks", "reach2d", names=str(recipe))
    refused(capsys, "reproduce", "--report-only", "--out", tmp_path / "rep", names="results.md")
    line = refused(capsys, "plot-train", run_copy, "--out", tmp_path / "x.txt", names="x.txt")
    assert "png" in line and "pdf" in line and "svg" in line
    line = refused(capsys, "plot-train", run_copy, "--out", tmp_path / "ev", names="ev")  # no ./ev.png
    assert snapshot(tmp_path) == before


# ------------------------------------------------------------------ damaged results under a reproduction
DAMAGE = {
    "garbage": "not json at all",
    "truncated": '{"task": "reach2d", "method": "dp", "episodes": 2, "succ',
    "a list": "[1, 2, 3]",
    "no method": json.dumps({"task": "reach2d", "split": "test", "episodes": 1, "max_attempts": 3,
                             "scenarios": [0], "attempts": [1], "successes": [1], "success_rate": 1.0}),
    "NaN": json.dumps({"task": "reach2d", "method": "dp", "split": "test", "episodes": 1, "max_attempts": 3,
                       "scenarios": [0], "attempts": [1], "successes": [1], "success_rate": float("nan")}),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_report_only_over_a_damaged_results_file_names_it(tmp_path, capsys, damage):
    good = {"task": "reach2d", "method": "dp_star", "split": "test", "episodes": 2, "max_attempts": 3,
            "scenarios": [0, 1], "attempts": [1, 2], "successes": [1, 0], "success_rate": 0.5}
    for method in ("dp", "dp_star"):
        (tmp_path / "out" / "reach2d" / method / "seed0").mkdir(parents=True)
    (tmp_path / "out" / "reach2d" / "dp_star" / "seed0" / "results.json").write_text(json.dumps(good))
    bad = tmp_path / "out" / "reach2d" / "dp" / "seed0" / "results.json"
    bad.write_text(DAMAGE[damage])
    before = snapshot(tmp_path)
    refused(capsys, "reproduce", "--report-only", "--out", tmp_path / "out", names=str(bad))
    assert snapshot(tmp_path) == before


# ------------------------------------------------------------------ ownership: --overwrite replaces only what ccdp wrote
def test_overwrite_never_deletes_the_input_demos(tmp_path, capsys):
    run = tmp_path / "baseB"
    assert main(["train", DP, "--out", str(run), *SMALL]) == 0
    capsys.readouterr()
    before = snapshot(tmp_path)
    refused(capsys, "train", DP, "--out", run, "--demos", run / "demos", "--overwrite", *SMALL, names="--demos")
    assert snapshot(tmp_path) == before and (run / "demos" / "meta.json").is_file()


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_a_folder_ccdp_did_not_write_is_never_taken_for_a_run_or_a_dataset(tmp_path, capsys, overwrite):
    copy = tmp_path / "rcopy"
    shutil.copytree(ROOT / "recipes", copy)
    folder = copy / "reach2d"
    before = snapshot(tmp_path)
    count = len(list(folder.iterdir()))
    line = refused(capsys, "train", folder / "dp.yaml", "--out", folder, *overwrite, *SMALL, names=str(folder))
    assert f"a folder of {count} files that ccdp did not write" in line and "already holds" not in line
    refused(capsys, "demos", "reach2d", "--episodes", "5", "--out", folder, *overwrite, names=str(folder))
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("command", [["train", DP, *SMALL], ["demos", "reach2d", "--episodes", "5"]])
def test_a_users_file_is_never_turned_into_a_run_or_a_dataset(tmp_path, capsys, command):
    user = tmp_path / "notes.txt"
    user.write_text("mine\n")
    before = snapshot(tmp_path)
    for extra in ([], ["--overwrite"]):
        assert "is a file" in refused(capsys, *command, "--out", user, *extra, names=str(user))
    assert snapshot(tmp_path) == before


def test_render_and_plot_train_do_not_replace_a_file_without_overwrite(run_copy, tmp_path, capsys):
    picture = tmp_path / "F.png"
    picture.write_bytes(b"mine")
    before = snapshot(tmp_path)
    refused(capsys, "render", "reach2d", "--out", picture, names=str(picture))
    refused(capsys, "plot-train", run_copy, "--out", picture, names=str(picture))
    assert snapshot(tmp_path) == before
    assert main(["render", "reach2d", "--out", str(picture), "--overwrite"]) == 0
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_eval_outputs_must_be_distinct_and_of_their_kind(run_copy, tmp_path, capsys):
    (tmp_path / "ev").mkdir()
    same = tmp_path / "ev" / "s.mp4"
    before = snapshot(tmp_path)
    refused(capsys, "eval", run_copy, "--out", same, "--video", same, "--overwrite", names="FILE.json")
    json_path = tmp_path / "ev" / "s.json"
    refused(capsys, "eval", run_copy, "--out", json_path, "--video", json_path, "--overwrite", names="FILE.mp4")
    video = tmp_path / "ev" / "v.mp4"
    video.write_bytes(b"an older video")
    before = snapshot(tmp_path)
    refused(capsys, "eval", run_copy, "--episodes", "2", "--out", json_path, "--video", video, names=str(video))
    assert snapshot(tmp_path) == before  # refused before the evaluation: no JSON written


@contextlib.contextmanager
def inside(folder: Path):
    old = Path.cwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(old)


def test_the_current_folder_and_broken_links_are_refused(tmp_path, capsys):
    run = tmp_path / "owi"
    assert main(["train", DP, "--out", str(run), *SMALL]) == 0
    dataset = tmp_path / "data"
    assert main(["demos", "reach2d", "--episodes", "5", "--out", str(dataset)]) == 0
    capsys.readouterr()
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    before = snapshot(tmp_path)
    with inside(run):
        refused(capsys, "train", DP, "--out", ".", "--overwrite", *SMALL, names="current folder")
    with inside(dataset):
        refused(capsys, "demos", "reach2d", "--episodes", "5", "--out", ".", "--overwrite", names="current folder")
    assert "does not exist" in refused(capsys, "train", DP, "--out", tmp_path / "dangling", *SMALL,
                                       names="dangling")
    assert "loop" in refused(capsys, "demos", "reach2d", "--episodes", "5", "--out", tmp_path / "loop",
                             names="loop")
    assert snapshot(tmp_path) == before
    assert not list(tmp_path.glob(".*new-*")) and not list(tmp_path.glob(".*old-*"))


# ------------------------------------------------------------------ truthful runs
@pytest.mark.parametrize("change, key", [("seed=1", "seed"), ("demos.episodes=50", "demos.episodes")])
def test_a_resume_that_changes_the_demos_is_refused(run_copy, tmp_path, capsys, change, key):
    before = snapshot(tmp_path)
    line = refused(capsys, "train", DP, "--out", run_copy, "--resume", *SMALL, "--set", change, names=key)
    assert "RUN/demos" in line
    assert snapshot(tmp_path) == before


@pytest.fixture(scope="module")
def trained_ccdp(tmp_path_factory):
    run = tmp_path_factory.mktemp("trained_ccdp") / "run"
    assert main(["train", CCDP, "--out", str(run), *SMALL, "--set", "experts.recovery.data.states=8",
                 "--set", "experts.recovery.data.actions_per_state=4"]) == 0
    return run


def test_a_resume_with_another_method_is_refused(trained_ccdp, tmp_path, capsys):
    run = tmp_path / "ccdp_run"
    shutil.copytree(trained_ccdp, run)
    before = snapshot(tmp_path)
    refused(capsys, "train", DP, "--out", run, "--resume", *SMALL, names="experts: prior, recovery, state -> policy")
    assert snapshot(tmp_path) == before


def test_a_second_writer_of_the_same_run_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    with exclusive(run):  # a first `ccdp train --out run` holds it
        before = snapshot(tmp_path)
        refused(capsys, "train", DP, "--out", run, *SMALL, names="another ccdp command")
        assert snapshot(tmp_path) == before
    assert main(["train", DP, "--out", str(run), *SMALL]) == 0  # released: the next one runs
    assert not list(tmp_path.glob(".*.lock"))


def test_an_interrupted_overwrite_names_no_temporary_path(tmp_path, capsys, monkeypatch):
    run = tmp_path / "owi"
    assert main(["train", DP, "--out", str(run), *SMALL]) == 0
    capsys.readouterr()
    before = snapshot(tmp_path)
    from ccdp.train import fit

    real = fit.fit_expert

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(fit, "fit_expert", interrupted)
    monkeypatch.setattr("ccdp.train.loop.fit_expert", interrupted)
    assert main(["train", DP, "--out", str(run), "--overwrite", *SMALL]) == 130
    out = capsys.readouterr().out
    assert ".new-" not in out and "is as it was" in out
    assert snapshot(tmp_path) == before
    monkeypatch.setattr("ccdp.train.loop.fit_expert", real)


def test_an_empty_set_value_is_refused(tmp_path, capsys):
    refused(capsys, "train", DP, "--out", tmp_path / "run", "--set", "train.steps=", names="train.steps")
    assert not (tmp_path / "run").exists()


def test_a_resumed_log_holds_every_step_once(tmp_path, monkeypatch):
    """A training killed after a log row that its last in-progress checkpoint does not cover, then resumed."""
    from ccdp.config.load import load_recipe
    from ccdp.demos.dataset import record_demos
    from ccdp.train.log import LossLog
    from ccdp.train.loop import train_run

    recipe = load_recipe(DP, overrides=["train.steps=100", "demos.episodes=8"])
    demos, _ = record_demos("reach2d", 8, seed=0, progress=False)
    write_row = LossLog.write

    def killed_at_75(self, expert, step, loss, lr):
        if step == 75:
            raise SystemExit("killed")  # not a Ctrl-C: no checkpoint is written on the way out
        write_row(self, expert, step, loss, lr)

    monkeypatch.setattr(LossLog, "write", killed_at_75)
    with pytest.raises(SystemExit):
        train_run(recipe, tmp_path / "run", demos, progress=False, save_every=40, logger="none")
    monkeypatch.setattr(LossLog, "write", write_row)
    train_run(recipe, tmp_path / "run", demos, resume=True, progress=False, save_every=40, logger="none")
    with (tmp_path / "run" / "train_log.csv").open(newline="") as f:
        rows = [(r["expert"], r["phase"], int(r["step"])) for r in csv.DictReader(f)]
    assert len(rows) == len(set(rows)) and (rows[0][0], 50) in {(e, s) for e, _, s in rows}
    assert sorted(s for _, _, s in rows) == [0, 25, 50, 75, 99]


# ------------------------------------------------------------------ no double counting
@pytest.mark.parametrize("flag, value", [("--methods", "dp,dp"), ("--tasks", "reach2d,reach2d")])
def test_a_repeated_task_or_method_is_refused(tmp_path, capsys, flag, value):
    refused(capsys, "reproduce", "--out", tmp_path / "rep", "--tasks", "reach2d", flag, value, names=flag)
    assert not (tmp_path / "rep").exists()


# ------------------------------------------------------------------ the Python API guards
def test_the_policy_refuses_what_it_cannot_act_on(trained):
    from ccdp.policy.policy import CCDPPolicy

    policy = CCDPPolicy.from_run(trained)
    good = TensorDict({"observation": torch.zeros(2, 2)}, batch_size=[2])
    assert torch.isfinite(policy.select_action(good)).all()
    with pytest.raises(PolicyInputError, match="non-finite"):
        policy.select_action(TensorDict({"observation": torch.full((2, 2), float("nan"))}, batch_size=[2]))
    with pytest.raises(PolicyInputError, match="expects a TensorDict holding observation"):
        policy.select_action({"observation": torch.zeros(2, 2)})
    with pytest.raises(PolicyInputError, match="expects a TensorDict"):
        policy.select_action(torch.zeros(2, 2))


def test_a_change_of_batch_size_with_recorded_failures_is_refused(trained_ccdp):
    from ccdp.policy.policy import CCDPPolicy

    policy = CCDPPolicy.from_run(trained_ccdp)
    policy.select_action(TensorDict({"observation": torch.zeros(2, 2)}, batch_size=[2]))
    policy.record_outcome(torch.tensor([True, False]))
    with pytest.raises(PolicyInputError, match="call reset"):
        policy.select_action(TensorDict({"observation": torch.zeros(3, 2)}, batch_size=[3]))
    policy.reset()
    assert policy.select_action(TensorDict({"observation": torch.zeros(3, 2)}, batch_size=[3])).shape[0] == 3


def test_every_file_of_a_run_is_written_readable_by_others(trained):
    modes = {p.relative_to(trained).as_posix(): p.stat().st_mode & 0o777 for p in trained.rglob("*")
             if p.is_file() and "demos" not in p.parts and "logs" not in p.parts}
    assert modes["recipe.yaml"] == 0o644  # the shared atomic writer's mode, not mkstemp's 0600
    assert {m for m in modes.values()} <= {0o644}, modes


def test_a_reproduction_killed_early_is_still_recognized_as_one(tmp_path):
    from ccdp.reproduce.jobs import is_reproduction

    out = tmp_path / "quick"
    (out / "button_pressing" / "demos" / "40ep-seed0-H0L8p8").mkdir(parents=True)
    assert is_reproduction(out)
    (out / "button_pressing" / "dp" / "seed0").mkdir(parents=True)
    assert is_reproduction(out)
    (out / "notes.txt").write_text("mine")
    assert not is_reproduction(out)
