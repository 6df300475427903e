"""``ccdp reproduce``: a reproduction killed at any point resumes to the very same results; shared experts are
trained once and give what training them alone gives; the report is redrawn from the results JSON alone.

A tiny reach2d reproduction (DP, DP*, CCDP; a few demos, train steps and episodes) runs in subprocesses, as a
user runs it: once uninterrupted, once killed (SIGKILL) between two runs and once interrupted (SIGINT) inside
a training, each then resumed with the same command. DP's expert is named and specified like CCDP's state
expert, so the two have one training record and CCDP borrows DP's network.
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch
import yaml

from ccdp.cli.parser import main

pytestmark = pytest.mark.slow  # subprocesses or long trainings: `pytest -m "not slow"` skips them

COMMON = {"task": "reach2d", "seed": 0, "horizon": {"history": 0, "predict": 1, "execute": 1},
          "demos": {"episodes": 16}, "diffusion": {"schedule": "cosine", "steps": 10},
          "sampler": {"type": "ddim", "steps": 3}, "train": {"steps": 40, "batch_size": 16, "lr": 1e-3},
          "failures": {"feature": "action", "delta_z": 0.3, "max_failures": 3},
          "eval": {"episodes": 6, "max_attempts": 3, "batch_size": 3}}
STATE = {"type": "mlp", "conditions": ["observation"], "hidden": [16]}
RECIPES = {
    "dp": {"method": "dp", "experts": {"state": STATE}, "graph": "state"},
    "dp_star": {"method": "dp_star", "graph": "policy",
                "experts": {"policy": {"type": "mlp", "conditions": ["observation", "region"], "hidden": [16]}},
                "failures": {"feature": "region", "delta_z": 0.3},
                "selector": {"type": "region", "regions": "labels", "mode": "uniform"}},
    "ccdp": {"method": "ccdp",
             "experts": {"prior": {"type": "mlp", "conditions": [], "hidden": [16]}, "state": STATE,
                         "recovery": {"type": "mlp", "conditions": ["failure"], "hidden": [16],
                                      "train": {"steps": 1500},  # in-progress checkpoints at 500, 1000
                                      "data": {"source": "recovery", "states": 8, "actions_per_state": 4}}},
             "graph": {"base": "prior", "terms": ["state", {"expert": "recovery", "foreach": "failures"}]}},
    # DP at CCDP's compute: its expert trained once (DP's), 4 ranked candidates after a failure
    "dp_candidates": {"method": "dp_candidates", "experts": {"state": STATE}, "graph": "state",
                      "candidates": {"count": 4, "keep": "likely", "expert": "graph"}},
}
REPORT = ("results.md", "results.csv")
RESULTS = [f"reach2d/{m}/seed0/results.json" for m in RECIPES]


@pytest.fixture(scope="module")
def recipes(tmp_path_factory):
    root = tmp_path_factory.mktemp("recipes")
    (root / "reach2d").mkdir()
    for method, recipe in RECIPES.items():
        (root / "reach2d" / f"{method}.yaml").write_text(yaml.safe_dump({**COMMON, **recipe}, sort_keys=False))
    (root / "button_pressing").mkdir()  # a second task, for --jobs (DP and CCDP only)
    for method in ("dp", "ccdp"):
        recipe = {**COMMON, **RECIPES[method], "task": "button_pressing"}
        (root / "button_pressing" / f"{method}.yaml").write_text(yaml.safe_dump(recipe, sort_keys=False))
    return root


def command(recipes, out, *extra):
    return [sys.executable, "-m", "ccdp", "reproduce", "--tasks", "reach2d", "--recipes", str(recipes),
            "--out", str(out), *extra]


def env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1"}


def run(args, **kw):
    done = subprocess.run(args, capture_output=True, text=True, env=env(), timeout=600, **kw)
    return done


def interrupt_when(args, path, sig):
    """Start ``args``; send ``sig`` as soon as ``path`` exists; returns (exit status, output)."""
    # SIGINT as a terminal's Ctrl-C sends it, even where this test runs in the background (which ignores it)
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    while proc.poll() is None and not path.exists():
        time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(sig)
    output, _ = proc.communicate(timeout=600)
    return proc.returncode, output


def files(out, names):
    """The files' bytes; the report's with its eval-seconds column left out (a measured time, not a result)."""
    return {name: without_wall_seconds(name, (out / name).read_bytes()) for name in names}


def without_wall_seconds(name, data: bytes) -> bytes:
    if name == "results.csv":
        rows = list(csv.reader(data.decode().splitlines()))
        column = rows[0].index("eval_wall_s")
        return "\n".join(",".join(r[:column] + r[column + 1:]) for r in rows).encode()
    if name == "results.md":  # the table's last column is the evaluation's wall seconds
        lines = data.decode().splitlines()
        return "\n".join(line.rsplit("|", 2)[0] if line.startswith("|") else line for line in lines).encode()
    return data


@pytest.fixture(scope="module")
def reference(recipes, tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "out"
    done = run(command(recipes, out))
    assert done.returncode == 0, done.stdout + done.stderr
    return out, done.stdout


def test_reproduction_writes_the_report_and_shares_the_demos_and_equal_experts(reference):
    out, stdout = reference
    for name in (*REPORT, *RESULTS, "success_rate.png", "success_by_attempt.png", "timings.json"):
        assert (out / name).is_file(), name
    table = (out / "results.md").read_text()
    for label in ("| reach2d | DP |", "| reach2d | DP + K |", "| reach2d | DP* |", "| reach2d | CCDP |"):
        assert label in table
    rows = {r["method"]: r for r in csv.DictReader((out / "results.csv").open())}
    # the cost columns: DP's chunk is its 3 DDIM steps (one chunk per attempt); DP + K's first attempt costs the
    # same, each later one 4 candidates x 3 steps and their ranking (4 x 2 x 5 noise levels); wall seconds timed
    assert float(rows["dp"]["denoiser_evaluations_per_attempt"]) == 3
    assert 3 < float(rows["dp_candidates"]["denoiser_evaluations_per_attempt"]) < 4 * 3 + 4 * 2 * 5
    assert all(float(r["eval_wall_s"]) > 0 for r in rows.values())
    assert "ε̂ evals / attempt" in table
    assert [p.name for p in (out / "reach2d" / "demos").iterdir()] == ["16ep-seed0-H0L1p1"]  # recorded once
    assert "reach2d/ccdp/seed0: reusing expert 'state' from reach2d/dp/seed0" in stdout
    assert "reach2d/dp_candidates/seed0: reusing expert 'state' from reach2d/dp/seed0" in stdout
    assert "reusing expert 'prior'" not in stdout and "reusing expert 'policy'" not in stdout


def test_a_shared_expert_equals_the_expert_trained_alone(reference, recipes, tmp_path):
    """CCDP's state expert, borrowed from DP, and CCDP's results equal a plain `ccdp run` of the CCDP recipe."""
    out, _ = reference
    alone = tmp_path / "alone"
    done = run([sys.executable, "-m", "ccdp", "run", str(recipes / "reach2d" / "ccdp.yaml"), "--out", str(alone)])
    assert done.returncode == 0, done.stdout + done.stderr
    shared = torch.load(out / "reach2d/ccdp/seed0/experts/state.pt", weights_only=True)["state_dict"]
    trained = torch.load(alone / "experts/state.pt", weights_only=True)["state_dict"]
    assert shared.keys() == trained.keys() and all(torch.equal(shared[k], trained[k]) for k in shared)
    assert (out / RESULTS[2]).read_bytes() == (alone / "results.json").read_bytes()


def test_killed_between_runs_and_inside_training_resumes_to_identical_results(reference, recipes, tmp_path):
    out, _ = reference
    resumed = tmp_path / "out"
    args = command(recipes, resumed)
    # 1. killed (no chance to clean up) as soon as DP's results are written: between two runs
    status, _ = interrupt_when(args, resumed / RESULTS[0], signal.SIGKILL)
    assert status == -signal.SIGKILL
    assert not (resumed / "results.md").exists()
    # 2. resumed, then interrupted with Ctrl-C while CCDP's recovery expert trains: at its first in-progress
    #    checkpoint (step 500 of 1500)
    ccdp = resumed / "reach2d/ccdp/seed0"
    status, output = interrupt_when(args, ccdp / "experts/recovery.recovery.partial.pt", signal.SIGINT)
    assert status == 130, output
    assert "the same command resumes" in output
    assert not (ccdp / "TRAINED").exists() and not (ccdp / "results.json").exists()
    # 3. resumed to the end: DP's run is not redone, the recovery training continues mid-way
    done = run(args)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "expert 'recovery' (recovery): continuing from step" in done.stdout
    assert "| reach2d/dp/seed0 |  | · | · |" in done.stdout  # finished before: neither trained nor evaluated
    assert files(resumed, (*REPORT, *RESULTS)) == files(out, (*REPORT, *RESULTS))
    # 4. once more: everything is finished, nothing is redone, the same report
    again = run(args)
    assert again.returncode == 0 and "reusing" not in again.stdout and "synthesizing" not in again.stdout
    assert files(resumed, (*REPORT, *RESULTS)) == files(out, (*REPORT, *RESULTS))


def test_report_only_redraws_the_report_from_the_json_files(reference, tmp_path, capsys):
    out, _ = reference
    before = files(out, REPORT)
    for name in (*REPORT, "success_rate.png", "success_by_attempt.png"):
        (out / name).unlink()
    assert main(["reproduce", "--report-only", "--out", str(out)]) == 0
    assert files(out, REPORT) == before
    assert (out / "success_rate.png").is_file() and (out / "success_by_attempt.png").is_file()
    assert main(["reproduce", "--report-only", "--out", str(tmp_path / "empty")]) == 2
    assert "holds no results" in capsys.readouterr().err


def test_a_run_folder_of_another_recipe_is_refused(reference, recipes, tmp_path, capsys):
    out, _ = reference
    changed = tmp_path / "recipes"
    (changed / "reach2d").mkdir(parents=True)
    for method in RECIPES:
        text = (recipes / "reach2d" / f"{method}.yaml").read_text()
        (changed / "reach2d" / f"{method}.yaml").write_text(text.replace("episodes: 6", "episodes: 5"))
    before = files(out, RESULTS)
    assert main(["reproduce", "--tasks", "reach2d", "--recipes", str(changed), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds a run of another recipe (eval.episodes" in err and "--overwrite" in err
    assert files(out, RESULTS) == before


def test_a_run_that_differs_only_in_its_sampling_keeps_its_experts_and_is_evaluated_again(reference, recipes,
                                                                                          tmp_path):
    """Candidates added (at the top and in the quick section, which the resolved recipe keeps) and the graph's
    foreach term averaged instead of summed: no expert is retrained, the run is evaluated again."""
    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    changed = tmp_path / "recipes"
    shutil.copytree(recipes, changed)
    path = changed / "reach2d" / "ccdp.yaml"
    cfg = yaml.safe_load(path.read_text())
    cfg["graph"]["terms"][1]["reduce"] = "mean"
    cfg["candidates"] = {"count": 4, "keep": "likely", "expert": "graph"}
    cfg["quick"] = {"candidates": {"count": 2}}
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    run_dir = out / "reach2d" / "ccdp" / "seed0"
    experts = {p.name: p.read_bytes() for p in (run_dir / "experts").glob("*.pt")}
    done = run(command(changed, out, "--methods", "ccdp"))
    assert done.returncode == 0, done.stdout + done.stderr
    assert {p.name: p.read_bytes() for p in (run_dir / "experts").glob("*.pt")} == experts  # none retrained
    assert "candidates" in (run_dir / "recipe.yaml").read_text() and "reduce: mean" in (run_dir / "recipe.yaml").read_text()
    assert "retrain" not in done.stdout.lower()
    stage = next(line for line in done.stdout.splitlines() if line.startswith("| reach2d/ccdp/seed0 |"))
    assert "·" not in stage  # resumed (every expert kept) and evaluated, not reused as finished
    assert json.loads((run_dir / "results.json").read_text())["episodes"] == 6


def test_videos_are_added_to_a_finished_reproduction(reference, recipes, tmp_path):
    """--videos on a finished reproduction redoes nothing and records the first test episode of each run
    (an MP4 and its middle frame as a PNG)."""
    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    before = files(out, (*REPORT, *RESULTS))
    done = run(command(recipes, out, "--methods", "ccdp", "--videos"))
    assert done.returncode == 0, done.stdout + done.stderr
    video = out / "videos" / "reach2d_ccdp.mp4"
    assert video.stat().st_size > 1000 and video.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    assert video.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # its still, for the README
    assert "| reach2d/ccdp/seed0 |  | · | · |" in done.stdout  # neither trained nor evaluated again
    assert files(out, RESULTS) == {k: v for k, v in before.items() if k in RESULTS}


def test_chains_in_two_processes_give_what_one_process_gives(recipes, tmp_path):
    """--jobs 2 runs reach2d's DP and CCDP (one chain: CCDP reuses DP's state expert) beside its DP* (another),
    one thread each here, on one set of demonstrations recorded first: the same results JSON, report and stage
    list as --jobs 1 at that thread count, and the shared expert trained once."""
    outs, outputs = {}, {}
    for jobs in ("1", "2"):
        outs[jobs] = tmp_path / f"jobs{jobs}"
        done = run(command(recipes, outs[jobs], "--methods", "dp,dp_star,ccdp", "--jobs", jobs))
        assert done.returncode == 0, done.stdout + done.stderr
        outputs[jobs] = done.stdout
    names = [*REPORT, *(f"reach2d/{m}/seed0/results.json" for m in ("dp", "dp_star", "ccdp"))]
    assert files(outs["2"], names) == files(outs["1"], names)
    assert "2 chains of runs in 2 processes at once, 1 torch thread(s) each" in outputs["2"]
    for output in outputs.values():
        assert "reach2d/ccdp/seed0: reusing expert 'state' from reach2d/dp/seed0" in output
    stages = {jobs: {what: sorted(v) for what, v in json.loads((out / "timings.json").read_text()).items()}
              for jobs, out in outs.items()}
    assert stages["2"] == stages["1"]  # both processes' stages, merged into one file
    assert len([what for what in stages["2"] if "/demos/" in what]) == 1  # recorded once, before the chains


def test_the_quick_runs_split_into_chains_that_share_no_training():
    """The shipped quick plan of object packing and button pressing: each CCDP run is chained to the DP run whose
    state expert it reuses (and BP's compute-matched DP to DP, whose policy it reuses); each DP* stands apart.
    No network of one chain could be cached from another, and a chain counts a network its runs share once."""
    from pathlib import Path

    from ccdp.reproduce.jobs import plan_jobs
    from ccdp.reproduce.scheduler import chain_work, chains, network_keys, training_work

    jobs = plan_jobs(Path("runs/quick"), tasks=["object_packing", "button_pressing"], methods=None, quick=True,
                     seed=0, recipes=Path(__file__).parents[1] / "recipes", train_seeds=[0])  # plans only
    found = chains(jobs)
    assert [[j.label.rsplit("/", 1)[0] for j in c] for c in found] == [
        ["object_packing/dp", "object_packing/ccdp"], ["object_packing/dp_star"],
        ["button_pressing/dp", "button_pressing/dp_candidates", "button_pressing/ccdp"],
        ["button_pressing/dp_star", "button_pressing/dp_star_candidates"]]
    keys = [{k for j in c for k in network_keys(j).values()} for c in found]
    assert all(not keys[a] & keys[b] for a in range(len(keys)) for b in range(a + 1, len(keys)))
    op = found[0]
    assert chain_work(op) < sum(training_work(j) for j in op)  # the state expert once
    assert chain_work(op) == training_work(op[1])  # CCDP trains all the DP trains, and more


@pytest.mark.parametrize("jobs", ["0", "two"])
def test_a_bad_jobs_count_exits_2_and_writes_nothing(recipes, tmp_path, capsys, jobs):
    out = tmp_path / "out"
    assert main(["reproduce", "--tasks", "reach2d", "--recipes", str(recipes), "--out", str(out),
                 "--jobs", jobs]) == 2
    err = capsys.readouterr().err
    assert "--jobs" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_the_largest_training_is_submitted_first_counting_unets_and_a_set_experts_encoder():
    """The shipped quick plan, in the order the stage times measure it (OP 636, BP about 320, DO 234 stage-seconds):
    object packing's temporal UNets make it the largest training (counted as an MLP of as many multiply-adds, it
    would rank below door opening); BP's set-conditioned recovery expert (φ on up to 24 slots per row) ranks BP
    second although its trunks are the smallest, and a smaller set_size makes the run smaller."""
    from pathlib import Path

    from ccdp.reproduce.jobs import plan_jobs
    from ccdp.reproduce.scheduler import training_work

    tasks = ["door_opening", "button_pressing", "object_manipulation", "object_packing", "bartender"]
    jobs = plan_jobs(Path("runs/quick"), tasks=tasks, methods=["dp", "dp_star", "ccdp"], quick=True, seed=0,
                     recipes=Path(__file__).parents[1] / "recipes", train_seeds=[0])  # plans only, writes nothing
    work = {t: sum(training_work(j) for j in jobs if j.task == t) for t in tasks}
    assert sorted(work, key=work.get, reverse=True)[:3] == ["object_packing", "button_pressing", "door_opening"], work
    op = [j for j in jobs if j.task == "object_packing"]
    assert all(j.recipe.experts[n]["type"] == "unet" for j in op for n in j.recipe.experts if n != "recovery")
    ccdp = next(j for j in jobs if j.task == "button_pressing" and j.method == "ccdp")
    before = training_work(ccdp)
    ccdp.recipe.experts["recovery"]["data"]["set_size"] = 12
    assert training_work(ccdp) < before


def test_an_interrupted_overwrite_leaves_the_finished_runs_as_they_were(reference, recipes, tmp_path, monkeypatch):
    out = tmp_path / "out"
    shutil.copytree(reference[0], out)
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("ccdp.train.loop.train_run", interrupted)
    assert main(["reproduce", "--tasks", "reach2d", "--methods", "dp", "--recipes", str(recipes), "--out", str(out),
                 "--overwrite", "--jobs", "1"]) == 130
    after = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    before.pop("timings.json"), after.pop("timings.json")  # the demonstrations recorded again: their stage time
    assert after == before  # the old run and its results.json / TRAINED are whole; no temporary is left
    assert not list(out.rglob(".*new-*"))
