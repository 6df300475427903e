"""demos -> train -> eval on reach2d, through the CLI and a real TorchRL Collector."""

import json
import shutil
import statistics
from pathlib import Path

import pytest
import torch
import yaml

from ccdp.cli.parser import main
from ccdp.demos.dataset import load_demos, record_demos, save_demos
from ccdp.errors import CheckpointError, DataError
from ccdp.evaluate.rollout import evaluate
from ccdp.runs.loading import TrainedRun, load_run
from ccdp.config.load import load_recipe, resolve_recipe_dict
from ccdp.runs.normalizers import Normalizers
from ccdp.runs.loading import build_networks
from ccdp import keys
from ccdp.evaluate.rollout import collect_episodes, make_eval_env, policy_seed
from ccdp.policy.assembly import build_policy
from ccdp.tasks.key_features import key_feature
from ccdp.tasks.reach2d import GOAL_RADIUS, GOALS

pytestmark = pytest.mark.slow  # subprocesses or long trainings: `pytest -m "not slow"` skips them

ROOT = Path(__file__).resolve().parents[1]


def tiny_recipe(tmp_path: Path, name: str = "ccdp", **overrides) -> Path:
    """The shipped reach2d recipe at test size (the smallest that trains a usable DP: ~30 s on one core)."""
    cfg = resolve_recipe_dict(ROOT / "recipes" / "reach2d" / f"{name}.yaml")  # its base merged in
    cfg.pop("quick", None)
    for spec in cfg["experts"].values():
        if "hidden" in spec:
            spec["hidden"] = [128, 128, 128]
        data = spec.get("data")
        if isinstance(data, dict) and data.get("source") == "recovery":
            data.update(states=40, actions_per_state=8)
    cfg["demos"] = {"episodes": 300}
    cfg["train"].update(steps=3000, batch_size=256)
    cfg["sampler"] = {"type": "ddpm"}
    cfg["eval"] = {"episodes": 60, "max_attempts": 3, "batch_size": 60}
    cfg.update(overrides)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    return path


def rollout_again(run_dir: Path, episodes: int, seed: int = 0, split: str = "test"):
    """The frames of ``ccdp eval``'s episodes 0 … episodes-1 (one batch), collected here again -> (run, [B, T])."""
    run = load_run(run_dir)
    env = make_eval_env(run.recipe, episodes, seed=seed, split=split)
    try:
        return run, collect_episodes(env, build_policy(run, seed=policy_seed(seed, split)),
                                     int(run.recipe.eval["max_attempts"]))
    finally:
        env.close()


def episode_ends(batch) -> list[int]:
    """Each env's first ``done`` frame: where the episode the metrics are read from ends."""
    done = batch["next", "done"].reshape(batch.batch_size)
    return [int(d.nonzero()[0]) if d.any() else done.shape[1] - 1 for d in done]


@pytest.fixture(scope="module")
def trained_dp(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dp")
    assert main(["run", str(tiny_recipe(tmp, "dp")), "--out", str(tmp / "run")]) == 0
    return tmp / "run"


def test_trained_dp_reaches_goals_far_more_often_than_untrained(trained_dp):
    trained = json.loads((trained_dp / "results.json").read_text())
    run = load_run(trained_dp)
    untrained_run = TrainedRun(trained_dp, run.recipe, build_networks(run.recipe), run.normalizers)
    untrained = evaluate(untrained_run, 60, seed=0, progress=False)
    assert trained["episodes"] == untrained["episodes"] == 60
    assert len(trained["attempts"]) == 60
    assert trained["success_rate"] >= 0.3, trained
    assert untrained["success_rate"] <= 0.1, untrained
    # DP ignores failures: it does come back to goals it already failed at
    assert trained["repeat_failure_rate"] > 0.2


def test_results_json_fields(trained_dp):
    result = json.loads((trained_dp / "results.json").read_text())
    for key in ("task", "method", "episodes", "seed", "success_rate", "implicit_objective_rate", "mean_attempts",
                "repeat_failure_rate", "attempts", "recipe"):
        assert key in result
    assert result["task"] == "reach2d" and result["method"] == "dp"
    assert result["implicit_objective_rate"] is None
    # recomputed from the episodes rolled out again, by hand: success judged from the physics (the robot's final
    # position within GOAL_RADIUS of a goal its scenario left open), repeats from the attempts' actions — catches a
    # success read off the wrong frame or episode, a repeat counted against the wrong failures, a wrong denominator
    run, batch = rollout_again(trained_dp, 60)
    ends = episode_ends(batch)
    solved = []
    for b, end in enumerate(ends):
        position = batch["next", keys.FINAL_STATE][b, end].double()
        open_goals = torch.tensor(GOALS)[~torch.tensor(result["scenarios"][b]["blocked"]).bool()]
        solved.append(bool(((open_goals - position).norm(dim=-1) < GOAL_RADIUS).any()))
    assert result["successes"] == solved
    assert result["success_rate"] == pytest.approx(sum(solved) / 60, abs=1e-6)  # a float32 mean
    z = run.normalizers.key_feature.normalize(key_feature(result["repeat_feature"])(batch, batch["next"]))
    attempt, failed = batch["next", keys.ATTEMPT].reshape(60, -1), batch["next", keys.FAILURE].reshape(60, -1)
    after_failure = repeats = 0
    for b, end in enumerate(ends):
        recorded = []  # the key features of this episode's failed attempts so far
        for t in range(end + 1):
            if attempt[b, t] <= (attempt[b, t - 1] if t else 0):
                continue  # not a new attempt
            if recorded:
                after_failure += 1
                repeats += any(float((z[b, t] - f).square().sum()) < result["delta_z"] for f in recorded)
            if failed[b, t]:
                recorded.append(z[b, t])
    assert after_failure > 0 and result["repeat_failure_rate"] == pytest.approx(repeats / after_failure, abs=1e-9)
    assert result["mean_attempts"] == pytest.approx(sum(result["attempts"]) / 60)
    assert all(1 <= a <= 3 for a in result["attempts"])
    assert result["split"] == "test" and len(result["scenarios"]) == 60
    assert set(result["scenarios"][0]) == {"blocked", "start"}  # reach2d's hidden parameters
    lo, hi = result["success_ci95"]
    assert lo < result["success_rate"] < hi and hi - lo < 0.3
    # the clamped denoising steps of the frames inside each first episode, summed by hand — catches counting the
    # frames of the episodes the collector starts after, or dropping some chunks' counts
    clipped = batch[keys.CLIPPED_STEPS].reshape(60, -1)
    assert result["clipped_steps"] == sum(int(clipped[b, :end + 1].sum()) for b, end in enumerate(ends))
    assert result["diverged_samples"] == 0
    # the evaluation's cost: every chunk inside a first episode costs the sampler's steps (DP: one ε̂ per step)
    steps = len(build_policy(run).sampler.timesteps())
    chunks = sum(end + 1 for end in ends)
    assert result["denoiser_evaluations"] == steps * chunks
    assert result["denoiser_evaluations_per_attempt"] == pytest.approx(steps * chunks / sum(result["attempts"]))


def test_eval_does_not_depend_on_the_batch_size(trained_dp, tmp_path):
    texts = []
    for b in (8, 40):
        out = tmp_path / f"b{b}.json"
        assert main(["eval", str(trained_dp), "--episodes", "40", "--batch-size", str(b), "--out", str(out)]) == 0
        texts.append(out.read_text())
    assert texts[0] == texts[1]


def test_val_split_is_other_scenarios(trained_dp, tmp_path):
    out = tmp_path / "val.json"
    assert main(["eval", str(trained_dp), "--episodes", "20", "--split", "val", "--out", str(out)]) == 0
    val = json.loads(out.read_text())
    test = json.loads((trained_dp / "results.json").read_text())
    assert val["split"] == "val" and val["scenarios"] != test["scenarios"][:20]


def test_ccdp_repeats_less_than_dp_and_learns_the_hole(trained_dp, tmp_path):
    """The paper's claim on reach2d: the recovery expert avoids what failed, so CCDP repeats failures less."""
    assert main(["run", str(tiny_recipe(tmp_path, "ccdp")), "--out", str(tmp_path / "ccdp")]) == 0
    ccdp = json.loads((tmp_path / "ccdp" / "results.json").read_text())
    dp = json.loads((trained_dp / "results.json").read_text())
    hole = json.loads((tmp_path / "ccdp" / "recovery" / "recovery.json").read_text())["check"]["hole_ratio"]
    assert hole < 0.5, hole
    assert ccdp["repeat_failure_rate"] < dp["repeat_failure_rate"], (ccdp, dp)


def test_eval_cli_matches_run(trained_dp, tmp_path):
    out = tmp_path / "eval.json"
    assert main(["eval", str(trained_dp), "--episodes", "60", "--seed", "0", "--out", str(out)]) == 0
    again = json.loads(out.read_text())
    first = json.loads((trained_dp / "results.json").read_text())
    assert again == first


def test_same_seed_same_results(tmp_path):
    recipe = tiny_recipe(tmp_path, "dp", train={"steps": 60, "batch_size": 64, "lr": 1e-3}, demos={"episodes": 20},
                         eval={"episodes": 12, "max_attempts": 3, "batch_size": 6})
    results = []
    for name in ("a", "b"):
        assert main(["run", str(recipe), "--out", str(tmp_path / name), "--seed", "3"]) == 0
        results.append((tmp_path / name / "results.json").read_text())
    assert results[0] == results[1]
    assert json.loads(results[0])["seed"] == 3


# ------------------------------------------------------------------ bad input
def test_missing_dataset_exits_2(tmp_path, capsys):
    recipe = tiny_recipe(tmp_path, "dp")
    code = main(["train", str(recipe), "--out", str(tmp_path / "run"), "--demos", str(tmp_path / "nope")])
    err = capsys.readouterr().err
    assert code == 2 and "nope" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_truncated_dataset_is_reported(tmp_path, capsys):
    data, meta = record_demos("reach2d", 8, seed=0, progress=False)
    path = save_demos(data, meta, tmp_path / "demos")
    victim = next(p for p in (path / "data").rglob("*.memmap"))
    victim.write_bytes(victim.read_bytes()[:7])
    with pytest.raises(DataError, match="corrupt or truncated"):
        load_demos(path)
    code = main(["train", str(tiny_recipe(tmp_path, "dp")), "--out", str(tmp_path / "run"), "--demos", str(path)])
    assert code == 2 and "corrupt or truncated" in capsys.readouterr().err
    assert victim.exists()  # nothing on disk was removed


def test_dataset_horizon_mismatch(tmp_path):
    data, meta = record_demos("reach2d", 4, seed=0, progress=False, history=1)
    path = save_demos(data, meta, tmp_path / "demos")
    with pytest.raises(DataError, match="horizon.history"):
        load_demos(path, horizon={"history": 0, "predict": 1, "execute": 1})


def test_corrupt_checkpoint_exits_2_and_is_kept(trained_dp, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(trained_dp, run)
    ckpt = run / "experts" / "policy.pt"
    ckpt.write_bytes(b"not a checkpoint")
    code = main(["eval", str(run), "--episodes", "4", "--seed", "0", "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert code == 2 and "policy.pt" in err and "corrupt" in err and "Traceback" not in err
    assert ckpt.read_bytes() == b"not a checkpoint"
    assert not (tmp_path / "r.json").exists()


def test_missing_run_and_unknown_task_exit_2(tmp_path, capsys):
    assert main(["eval", str(tmp_path / "none"), "--episodes", "2", "--out", str(tmp_path / "x.json")]) == 2
    assert "not a ccdp run directory" in capsys.readouterr().err
    assert main(["demos", "no_such_task", "--episodes", "2", "--out", str(tmp_path / "d")]) == 2
    assert "unknown task 'no_such_task'" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_resume_keeps_finished_experts(tmp_path):
    recipe = tiny_recipe(tmp_path, "ccdp", train={"steps": 30, "batch_size": 64, "lr": 1e-3}, demos={"episodes": 20})
    data, meta = record_demos("reach2d", 20, seed=0, progress=False)
    save_demos(data, meta, tmp_path / "demos")
    run = tmp_path / "run"
    args = ["train", str(recipe), "--out", str(run), "--demos", str(tmp_path / "demos")]
    assert main(args) == 0
    prior = (run / "experts" / "prior.pt").stat().st_mtime_ns
    (run / "experts" / "recovery.pt").unlink()  # as if interrupted before the recovery expert
    (run / "TRAINED").unlink()
    assert main(args + ["--resume"]) == 0
    assert (run / "experts" / "prior.pt").stat().st_mtime_ns == prior
    assert (run / "experts" / "recovery.pt").exists()
    stats = json.loads((run / "recovery" / "recovery.json").read_text())
    assert stats["sources"][0]["rows"] > 0 and "hole_ratio" in stats["check"]
    with pytest.raises(CheckpointError):
        (run / "normalizers.pt").write_bytes(b"")
        load_run(run)


def test_recipe_file_is_the_resolved_one(trained_dp):
    recipe = load_recipe(trained_dp / "recipe.yaml")
    assert recipe.task == "reach2d" and recipe.train["steps"] == 3000
    assert torch.load(trained_dp / "experts" / "policy.pt", weights_only=True)["format"] == 1


def test_run_refuses_to_overwrite_a_trained_run(trained_dp, capsys):
    before = (trained_dp / "experts" / "policy.pt").read_bytes()
    code = main(["run", str(trained_dp / "recipe.yaml"), "--out", str(trained_dp)])
    assert code == 2 and "--overwrite" in capsys.readouterr().err
    assert (trained_dp / "experts" / "policy.pt").read_bytes() == before


def test_reproduce_writes_table_and_figures(tmp_path):
    recipes = tmp_path / "recipes" / "reach2d"
    recipes.mkdir(parents=True)
    tiny = tiny_recipe(tmp_path, "dp", train={"steps": 50, "batch_size": 64, "lr": 1e-3}, demos={"episodes": 20},
                       eval={"episodes": 8, "max_attempts": 3, "batch_size": 8})
    shutil.copy(tiny, recipes / "dp.yaml")
    shutil.copy(tiny, recipes / "ccdp.yaml")  # marks reach2d as a reproducible task
    out = tmp_path / "out"
    args = ["reproduce", "--out", str(out), "--methods", "dp", "--recipes", str(tmp_path / "recipes")]
    assert main(args + ["--train-seeds", "0,1"]) == 0
    runs = [json.loads((out / "reach2d" / "dp" / f"seed{k}" / "results.json").read_text()) for k in (0, 1)]
    rates = [r["success_rate"] for r in runs]
    mean, std = statistics.fmean(rates), statistics.stdev(rates)
    table = (out / "results.md").read_text()
    assert f"| reach2d | DP | {100 * mean:.0f} ± {100 * std:.0f} |" in table or (std == 0 and f"| {100 * mean:.0f} |"
                                                                                    in table), table
    assert (out / "results.csv").read_text().startswith("task,method,train_seed,split,episodes")
    assert (out / "success_rate.png").read_bytes()[:4] == b"\x89PNG"
    before = (out / "results.md").read_bytes()
    assert main(args + ["--train-seeds", "0,1"]) == 0  # a second call keeps the finished runs (resumable)
    assert (out / "results.md").read_bytes() == before


def test_deployment_api_as_the_readme_shows(trained_dp):
    """CCDPPolicy.from_run / reset / select_action / record_outcome, driving the env by hand."""
    from ccdp.policy.policy import CCDPPolicy
    from ccdp.tasks import make_env

    policy = CCDPPolicy.from_run(trained_dp, device="cpu")
    env = make_env("reach2d", batch_size=4, split="val")
    observation_td = env.reset()
    policy.reset()
    action = policy.select_action(observation_td)
    assert action.shape == (4, 2)
    out = env.step(observation_td.set("action", action.unsqueeze(1)))
    policy.record_outcome(failed=out["next", "failure"].reshape(4))
    assert policy.memory.fill(observation_td.clone())["failures", "mask"].sum() == out["next", "failure"].sum()
    policy.reset()  # a new batch size: the failures of the 4 scenes are forgotten first
    single = policy.select_action(env.reset()[0])  # an unbatched observation gives one waypoint
    assert single.shape == (2,)


def test_eval_records_the_first_episode_as_a_video(trained_dp, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    video = tmp_path / "first.mp4"
    args = ["eval", str(trained_dp), "--episodes", "4", "--out", str(tmp_path / "r.json"), "--video", str(video)]
    assert main(args) == 0
    assert video.stat().st_size > 1000
    before = video.read_bytes()
    again = ["eval", str(trained_dp), "--episodes", "4", "--out", str(tmp_path / "r2.json"), "--video", str(video)]
    assert main(again) == 2  # an existing video is not replaced without --overwrite ...
    assert video.read_bytes() == before and not (tmp_path / "r2.json").exists()  # ... and nothing was written
