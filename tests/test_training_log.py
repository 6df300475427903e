"""Training logs (issue 12 item 6): RUN/train_log.csv with a phase column, a validation loss on held-out
demonstrations (overall and per noise-level bucket) that leaves the training untouched, TorchRL's CSVLogger
beside it, and `ccdp plot-train RUN`."""

import csv
import importlib.util
from pathlib import Path

import pytest
import torch
import yaml

from ccdp.cli import main
from ccdp.data import load_demos, record_demos
from ccdp.recipe import load_recipe
from ccdp.run import expert_seed, load_run, train_seed_of
from ccdp.training import ValidationLoss, train_run
from ccdp.training_data import TrainingData, heldout_episodes, record_heldout
from ccdp.training_log import COLUMNS, read_log
from ccdp.training_plan import FitStep
from ccdp.diffusion import build_schedule

GOOD = Path(__file__).parent / "recipes_good"


def shared_recipe(steps: int = 101) -> dict:
    """tests/recipes_good/shared.yaml (one network, views prior/state/recovery, trained on [demos, recovery]),
    made tiny: 10 demonstrations, 8 x 4 recovery candidates, ``steps`` optimizer steps per phase."""
    cfg = yaml.safe_load((GOOD / "shared.yaml").read_text())
    cfg.update(seed=0, demos={"episodes": 10}, horizon={"history": 0, "predict": 1, "execute": 1},
               diffusion={"schedule": "cosine", "steps": 10}, sampler={"type": "ddim", "steps": 2},
               train={"steps": steps, "batch_size": 16, "lr": 1e-3},
               eval={"episodes": 2, "max_attempts": 2, "batch_size": 2})
    cfg["experts"]["net"]["hidden"] = [16]
    cfg["experts"]["net"]["data"][1].update(states=8, actions_per_state=4)
    return cfg


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """`ccdp train` of a shared network (two phases) that records its own demonstrations."""
    tmp = tmp_path_factory.mktemp("log")
    recipe = tmp / "shared.yaml"
    recipe.write_text(yaml.safe_dump(shared_recipe()))
    run = tmp / "run"
    assert main(["train", str(recipe), "--out", str(run)]) == 0
    return run


def test_log_has_phases_that_do_not_overwrite_each_other(trained):
    with (trained / "train_log.csv").open(newline="") as f:
        assert next(csv.reader(f)) == COLUMNS
    rows = read_log(trained / "train_log.csv")
    by_phase = {p: [r["step"] for r in rows if r["expert"] == "net" and r["phase"] == p] for p in ("demos", "recovery")}
    assert by_phase["demos"] == [0, 25, 50, 75, 100] == by_phase["recovery"]  # two series, each from step 0
    assert all(r["loss"] > 0 and r["lr"] >= 0 and r["grad_norm"] > 0 for r in rows)  # lr: 0 at the cosine's end


def test_validation_loss_on_held_out_demos_per_noise_bucket(trained):
    rows = read_log(trained / "train_log.csv")
    with_val = [r for r in rows if r["val_loss"] is not None]
    assert [(r["phase"], r["step"]) for r in with_val] == [("demos", 0), ("demos", 100), ("recovery", 0),
                                                            ("recovery", 100)]
    for r in with_val:
        buckets = [r[f"val_loss_t{k}"] for k in range(5)]
        assert all(b > 0 for b in buckets)
        assert r["val_loss"] == pytest.approx(sum(buckets) / 5, rel=1e-4)  # equal rows per bucket
    first, last = with_val[0], with_val[1]
    assert last["val_loss"] < first["val_loss"]  # it learns: held-out ε-MSE falls


def test_logged_validation_loss_is_the_saved_weights_on_the_held_out_demos(trained):
    """The last row's val_loss is recomputed from the checkpoint (its EMA weights) and the held-out episodes
    that follow the run's own demonstrations in the demo stream."""
    run = load_run(trained)
    demos, meta = load_demos(trained / "demos")
    assert meta["next_episode"] >= meta["episodes"] == 10
    heldout = record_heldout(meta)
    assert heldout is not None and int(heldout["episode"].max()) + 1 == heldout_episodes(10) == 2
    data = TrainingData(run.recipe, demos, run.normalizers, build_schedule(run.recipe.diffusion), heldout=heldout)
    step = FitStep("net", "recovery", (), seed=0, final=True)
    validation = data.validation_for(step, run.experts)
    assert not validation.present["failure"].any()  # held-out demos carry no failure: it is null
    schedule = build_schedule(run.recipe.diffusion)
    seed = expert_seed(train_seed_of(run.recipe), "net/recovery")
    recomputed = ValidationLoss(validation, schedule, seed=seed)(run.experts["net"])
    logged = [r for r in read_log(trained / "train_log.csv") if r["phase"] == "recovery"][-1]
    assert logged["val_loss"] == pytest.approx(recomputed["val_loss"], rel=1e-4)


def test_held_out_demos_leave_the_training_unchanged(tmp_path):
    recipe = load_recipe(shared_recipe(steps=30))
    demos, meta = record_demos("reach2d", 10, seed=0, history=0, predict=1, execute=1, progress=False)
    with_val = train_run(recipe, tmp_path / "a", demos, progress=False, demos_meta=meta)
    without = train_run(recipe, tmp_path / "b", demos, progress=False, logger="none")
    a, b = with_val["net"].state_dict(), without["net"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(r["val_loss"] is not None for r in read_log(tmp_path / "a" / "train_log.csv"))
    assert all(r["val_loss"] is None for r in read_log(tmp_path / "b" / "train_log.csv"))
    assert not (tmp_path / "b" / "logs").exists()


def test_torchrl_csv_logger_and_recovery_statistics(trained):
    scalars = trained / "logs" / "train" / "scalars"
    for phase in ("demos", "recovery"):
        lines = (scalars / "net" / phase / "loss.csv").read_text().splitlines()
        assert [int(line.split(",")[0]) for line in lines] == [0, 25, 50, 75, 100]
    assert (scalars / "net" / "recovery" / "val_loss.csv").exists()
    stats = yaml.safe_load((trained / "recovery" / "net.json").read_text())
    assert stats["sources"][0]["kept_pairs"] > 0 and "hole_ratio" in stats["check"]
    kept = (scalars / "net" / "recovery_data0" / "kept_pairs.csv").read_text().strip().split(",")
    assert float(kept[1]) == stats["sources"][0]["kept_pairs"]


@pytest.mark.skipif(importlib.util.find_spec("matplotlib") is None, reason="needs the [viz] extra")
def test_plot_train_draws_a_png(trained, tmp_path, capsys):
    out = tmp_path / "curves.png"
    assert main(["plot-train", str(trained), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    assert main(["plot-train", str(tmp_path / "nothing")]) == 2
    assert "train_log.csv: no training log" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("wandb") is not None, reason="wandb is installed here")
def test_an_unavailable_logger_is_refused_before_any_write(tmp_path, capsys):
    recipe = tmp_path / "r.yaml"
    recipe.write_text(yaml.safe_dump(shared_recipe()))
    assert main(["train", str(recipe), "--out", str(tmp_path / "run"), "--logger", "wandb"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--logger wandb" in err[0] and "pip install wandb" in err[0]
    assert not (tmp_path / "run").exists()
