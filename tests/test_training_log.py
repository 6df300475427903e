"""Training logs: RUN/train_log.csv with a phase column, a validation loss on held-out
demonstrations (overall and per noise-level bucket) that leaves the training untouched, TorchRL's CSVLogger
beside it, and `ccdp plot-train RUN`."""

import csv
import importlib.util
import math
from pathlib import Path

import pytest
import torch
import yaml

from ccdp.cli.parser import main
from ccdp.demos.dataset import load_demos, record_demos
from ccdp.config.load import load_recipe

from ccdp.runs.loading import load_run
from ccdp.train.fit import ValidationLoss
from ccdp.train.loop import train_run
from ccdp.train.data import TrainingData, heldout_episodes, record_heldout
from ccdp.train.log import COLUMNS, read_log
from ccdp.train.plan import FitStep
from ccdp.diffusion import build_schedule
from ccdp import keys
from ccdp.runs.loading import build_networks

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
    # lr: the warm-up then cosine schedule in closed form, as the scheduler leaves it after step s (the rate of step
    # s + 1; 0 at the cosine's end) — catches a wrong warm-up length, a cosine that does not end at 0, lr logged
    # from another phase's schedule or before its step
    recipe = load_recipe(trained / "recipe.yaml")
    train = recipe.train_for("net")
    steps, base = int(train["steps"]), float(train["lr"])
    warmup = min(100, steps // 10)
    for r in rows:
        k = r["step"] + 1
        factor = (k + 1) / warmup if k < warmup else 0.5 * (1 + math.cos(math.pi * (k - warmup) / (steps - warmup)))
        assert r["lr"] == pytest.approx(base * factor, rel=1e-5, abs=1e-12), r
    assert rows[-1]["lr"] == 0.0
    # loss, grad_norm: the demonstrations phase's step 0 recomputed by hand — the network's initialization (seed
    # net/init), the fitting's first draws (seed net: an epoch's permutation, t, ε, the observation's dropout; the
    # failure is null on every demonstration), its ε-MSE and the gradient's norm before clipping — catches a loss
    # logged after the optimizer step, from the EMA weights or scaled, and a norm logged after clipping
    demos, _ = load_demos(trained / "demos")
    normalizers = load_run(trained).normalizers
    schedule = build_schedule(recipe.diffusion)
    net = build_networks(recipe)["net"]
    net.normalizers["observation"].fit(demos[keys.OBSERVATION])
    net.core.set_action_normalizer(normalizers.action)
    a0_all = normalizers.action.normalize(demos[keys.ACTION_CHUNK])
    M = a0_all.shape[0]
    batch = min(int(train["batch_size"]), M)
    g = torch.Generator().manual_seed(recipe.plan.networks["net"].seeds.demos)
    idx = torch.randperm(M, generator=g)[:batch]
    t = torch.randint(0, schedule.num_steps, (batch,), generator=g)
    noise = torch.randn(a0_all[idx].shape, generator=g)
    null = {"observation": torch.rand(batch, generator=g) < float(recipe.experts["net"]["condition_dropout"]),
            "failure": torch.ones(batch, dtype=torch.bool)}
    conditions = {"observation": demos[keys.OBSERVATION][idx],
                  "failure": torch.zeros(batch, net.condition_dims["failure"])}
    net.train()
    eps = net.predict(schedule.add_noise(a0_all[idx], noise, t), t, conditions, null_mask=null)
    loss = (eps - noise).square().mean()
    loss.backward()
    norm = torch.cat([p.grad.flatten() for p in net.parameters() if p.grad is not None]).norm()
    first = next(r for r in rows if r["phase"] == "demos" and r["step"] == 0)
    assert first["loss"] == pytest.approx(float(loss.detach()), rel=1e-5)
    assert first["grad_norm"] == pytest.approx(float(norm), rel=1e-5)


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
    seed = run.recipe.plan.networks["net"].seeds.recovery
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
