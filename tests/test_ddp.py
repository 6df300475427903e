"""DDP training: `torchrun --nproc_per_node 2 -m ccdp train` on the CPU (gloo). Rank 0 writes
the run — the same files as a one-process training, each log row once — the weights equal a one-process
training's up to summation order, and the run evaluates."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from ccdp.train import distributed
from ccdp.cli.parser import main
from ccdp.demos.dataset import record_demos, save_demos
from ccdp.runs.loading import load_run
from ccdp.train.log import read_log

pytestmark = pytest.mark.slow  # subprocesses or long trainings: `pytest -m "not slow"` skips them

GOOD = Path(__file__).parent / "recipes_good"


def tiny_ccdp() -> dict:
    """tests/recipes_good/ccdp.yaml (prior, state, recovery trained separately), made tiny; batches of 15 rows
    split into shards of 7 and 8."""
    cfg = yaml.safe_load((GOOD / "ccdp.yaml").read_text())
    cfg.update(demos={"episodes": 8}, diffusion={"schedule": "cosine", "steps": 10},
               sampler={"type": "ddim", "steps": 2}, train={"steps": 30, "batch_size": 15, "lr": 1e-3},
               eval={"episodes": 2, "max_attempts": 2, "batch_size": 2})
    for expert in cfg["experts"].values():
        expert["hidden"] = [16]
    cfg["experts"]["recovery"]["data"].update(states=8, actions_per_state=4)
    del cfg["quick"]  # its train.epochs would contradict train.steps
    return cfg


def files(run):
    return sorted(p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file())


def torchrun(*args, cwd):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("WORLD_SIZE", None)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "ccdp", *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ddp")
    recipe = tmp / "r.yaml"
    recipe.write_text(yaml.safe_dump(tiny_ccdp()))
    demos = tmp / "demos"
    save_demos(*record_demos("reach2d", 8, seed=0, progress=False), demos)
    ddp = tmp / "ddp"
    done = torchrun("train", str(recipe), "--out", str(ddp), "--demos", str(demos), cwd=tmp)
    assert done.returncode == 0, done.stderr[-3000:]
    single = tmp / "single"
    assert main(["train", str(recipe), "--out", str(single), "--demos", str(demos)]) == 0
    return ddp, single, done


def test_rank_0_alone_writes_the_run(runs):
    ddp, single, done = runs
    assert files(ddp) == files(single)  # what a one-process training writes, nothing more
    assert done.stdout.count("trained 3 network(s)") == 1  # rank 0 talks, rank 1 does not
    rows = read_log(ddp / "train_log.csv")
    keys = [(r["expert"], r["phase"], r["step"]) for r in rows]
    assert len(keys) == len(set(keys)) == len(read_log(single / "train_log.csv"))  # every row once
    lines = (ddp / "logs" / "train" / "scalars" / "prior" / "demos" / "loss.csv").read_text().splitlines()
    assert [int(line.split(",")[0]) for line in lines] == [0, 25, 29]


def test_ddp_weights_match_one_process_and_the_checkpoints_have_its_format(runs):
    ddp, single, _ = runs
    for name in ("prior", "state", "recovery"):
        a = torch.load(ddp / "experts" / f"{name}.pt", weights_only=True)
        b = torch.load(single / "experts" / f"{name}.pt", weights_only=True)
        assert a.keys() == b.keys() and a["record"] == b["record"] and a["spec"] == b["spec"]
        assert a["train_state"]["step"] == 30
        for key, value in b["state_dict"].items():
            torch.testing.assert_close(a["state_dict"][key], value, rtol=1e-3, atol=1e-4, msg=f"{name}.{key}")
    loss_ddp = [r["loss"] for r in read_log(ddp / "train_log.csv")]
    loss_one = [r["loss"] for r in read_log(single / "train_log.csv")]
    assert loss_ddp == pytest.approx(loss_one, rel=1e-3)  # the whole batch's loss, gathered over the shards


def test_the_ddp_run_loads_and_evaluates(runs, tmp_path):
    ddp, _, _ = runs
    assert set(load_run(ddp).experts) == {"prior", "state", "recovery"}
    out = tmp_path / "r.json"
    assert main(["eval", str(ddp), "--episodes", "2", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["episodes"] == 2 and 0 <= result["success_rate"] <= 1


def test_shards_are_disjoint_and_cover_the_batch(monkeypatch):
    monkeypatch.setattr(distributed, "world_size", lambda: 3)
    losses = torch.arange(16.0) ** 2  # per-row losses of one batch of 16 (shards of 5, 5, 6)
    seen, averaged = [], 0.0
    for rank in range(3):
        monkeypatch.setattr(distributed, "rank", lambda rank=rank: rank)
        part, share = distributed.shard(16)
        seen.extend(range(16)[part])
        averaged += share * losses[part].mean().item() / 3  # what DDP's gradient average amounts to
    assert seen == list(range(16))
    assert averaged == pytest.approx(losses.mean().item())
