"""Contracts of training: --resume compares every expert's stored record with the recipe, an
interrupted training continues mid-way (to the same weights), checkpoints carry what defines them."""

import json

import pytest
import torch
import yaml

from ccdp.cli.parser import main
from ccdp.demos.dataset import load_demos, record_demos, save_demos
from ccdp.errors import CheckpointError
from ccdp.runs.loading import load_run
from ccdp.config.load import load_recipe
from ccdp.train.log import LossLog
from ccdp.train.loop import train_run

CCDP = {"task": "reach2d", "seed": 0, "horizon": {"history": 0, "predict": 1, "execute": 1},
        "demos": {"episodes": 8},
        "experts": {"prior": {"type": "mlp", "conditions": [], "hidden": [16]},
                    "state": {"type": "mlp", "conditions": ["observation"], "hidden": [16]},
                    "recovery": {"type": "mlp", "conditions": ["failure"], "hidden": [16],
                                 "data": {"source": "recovery", "states": 8, "actions_per_state": 4}}},
        "graph": {"base": "prior", "terms": ["state", {"expert": "recovery", "foreach": "failures"}]},
        "diffusion": {"schedule": "cosine", "steps": 10}, "sampler": {"type": "ddim", "steps": 2},
        "train": {"steps": 20, "batch_size": 16, "lr": 1e-3},
        "eval": {"episodes": 2, "max_attempts": 2, "batch_size": 2}}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "demos"
    data, meta = record_demos("reach2d", 8, seed=0, progress=False)
    save_demos(data, meta, path)
    return path


def write(path, cfg):
    path.write_text(yaml.safe_dump(cfg))
    return path


def snapshot(run):
    return {p.relative_to(run).as_posix(): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def test_resume_keeps_unchanged_retrains_changed_and_says_so(tmp_path, demos, capsys):
    recipe = write(tmp_path / "r.yaml", CCDP)
    run = tmp_path / "run"
    assert main(["train", str(recipe), "--out", str(run), "--demos", str(demos)]) == 0
    before = snapshot(run)
    capsys.readouterr()
    changed = json.loads(json.dumps(CCDP))
    changed["experts"]["state"]["hidden"] = [24]
    assert main(["train", str(write(tmp_path / "r2.yaml", changed)), "--out", str(run), "--demos", str(demos),
                 "--resume"]) == 0
    out = capsys.readouterr().out
    assert "expert 'state' changed (spec.hidden" in out
    assert "expert 'recovery' depends on retrained 'state'" in out  # its data came from the old state expert
    assert "'prior'" not in out
    after = snapshot(run)
    assert after["experts/prior.pt"] == before["experts/prior.pt"]  # kept, not rewritten
    assert after["experts/state.pt"] != before["experts/state.pt"]
    assert after["experts/recovery.pt"] != before["experts/recovery.pt"]
    assert load_run(run).experts["state"].net.layers[0].out_features == 24
    # a resume with nothing changed retrains nothing
    assert main(["train", str(write(tmp_path / "r2.yaml", changed)), "--out", str(run), "--demos", str(demos),
                 "--resume"]) == 0
    assert "resume:" not in capsys.readouterr().out
    assert snapshot(run)["experts/recovery.pt"] == after["experts/recovery.pt"]


def test_interrupted_training_resumes_mid_way_to_the_same_weights(tmp_path, demos, monkeypatch):
    cfg = json.loads(json.dumps(CCDP))
    cfg["train"]["steps"] = 60
    recipe = load_recipe(cfg)
    dataset, _ = load_demos(demos)
    whole = train_run(recipe, tmp_path / "whole", dataset, progress=False, save_every=20)
    write_row = LossLog.write

    def interrupt(self, expert, step, loss, lr):
        if expert == "state" and step == 50:
            raise KeyboardInterrupt
        write_row(self, expert, step, loss, lr)

    monkeypatch.setattr(LossLog, "write", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train_run(recipe, tmp_path / "cut", dataset, progress=False, save_every=20)
    monkeypatch.setattr(LossLog, "write", write_row)
    partial = torch.load(tmp_path / "cut" / "experts" / "state.demos.partial.pt", weights_only=True)
    assert partial["train_state"]["step"] == 51  # saved on Ctrl-C, after the 51st step
    assert not (tmp_path / "cut" / "TRAINED").exists()
    resumed = train_run(recipe, tmp_path / "cut", dataset, resume=True, progress=False, save_every=20)
    assert not (tmp_path / "cut" / "experts" / "state.demos.partial.pt").exists()
    for name in ("prior", "state", "recovery"):
        a, b = whole[name].state_dict(), resumed[name].state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), name


def test_checkpoint_carries_versions_hash_schedule_and_optimizer(tmp_path, demos):
    recipe = write(tmp_path / "r.yaml", CCDP)
    assert main(["train", str(recipe), "--out", str(tmp_path / "run"), "--demos", str(demos)]) == 0
    ckpt = torch.load(tmp_path / "run" / "experts" / "prior.pt", weights_only=True)
    assert ckpt["versions"]["torch"] == torch.__version__ and ckpt["versions"]["ccdp"]
    assert isinstance(ckpt["recipe_hash"], str) and len(ckpt["recipe_hash"]) == 16
    assert ckpt["diffusion"]["config"] == {"schedule": "cosine", "steps": 10}
    assert ckpt["diffusion"]["betas"].shape == (10,)
    assert ckpt["train_state"]["step"] == 20 and ckpt["train_state"]["optimizer"]["state"]
    assert ckpt["record"]["spec"]["hidden"] == [16]


def test_loading_a_run_with_another_diffusion_schedule_names_both(tmp_path, demos, capsys):
    recipe = write(tmp_path / "r.yaml", CCDP)
    run = tmp_path / "run"
    assert main(["train", str(recipe), "--out", str(run), "--demos", str(demos)]) == 0
    cfg = yaml.safe_load((run / "recipe.yaml").read_text())
    cfg["sampler"] = {"type": "ddim", "steps": 3}  # sampler settings may change
    (run / "recipe.yaml").write_text(yaml.safe_dump(cfg))
    load_run(run)
    cfg["diffusion"]["steps"] = 5
    (run / "recipe.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(CheckpointError, match=r"experts trained on cosine/10 steps, the recipe asks for diffusion.steps 5"):
        load_run(run)
    assert main(["eval", str(run), "--episodes", "2", "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "prior.pt" in err[0] and "diffusion.steps 5" in err[0]


def test_refused_resume_leaves_the_run_byte_identical(tmp_path, demos, capsys):
    recipe = write(tmp_path / "r.yaml", CCDP)
    run = tmp_path / "run"
    assert main(["train", str(recipe), "--out", str(run), "--demos", str(demos)]) == 0
    before = snapshot(run)
    other = json.loads(json.dumps(CCDP))
    other["horizon"] = {"history": 1, "predict": 1, "execute": 1}  # not this run: refused before any write
    demos_h1 = tmp_path / "demos_h1"
    data, meta = record_demos("reach2d", 8, seed=0, progress=False, history=1)
    save_demos(data, meta, demos_h1)
    capsys.readouterr()
    code = main(["train", str(write(tmp_path / "o.yaml", other)), "--out", str(run), "--demos", str(demos_h1),
                 "--resume"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "recipe.yaml" in err[0] and "horizon" in err[0], err
    assert snapshot(run) == before
    # a corrupt checkpoint is refused as well, and kept
    (run / "experts" / "state.pt").write_bytes(b"junk")
    before = snapshot(run)
    assert main(["train", str(recipe), "--out", str(run), "--demos", str(demos), "--resume"]) == 2
    assert "state.pt" in capsys.readouterr().err and snapshot(run) == before


def test_resume_retrains_weights_that_no_longer_fit_the_network(tmp_path, demos, capsys):
    recipe = write(tmp_path / "r.yaml", CCDP)
    run = tmp_path / "run"
    assert main(["train", str(recipe), "--out", str(run), "--demos", str(demos)]) == 0
    path = run / "experts" / "prior.pt"
    ckpt = torch.load(path, weights_only=True)
    key = next(k for k in ckpt["state_dict"] if k.endswith("weight"))
    ckpt["state_dict"][key] = torch.zeros(3, 3)  # as if a plugin's network had changed under the same spec
    torch.save(ckpt, path)
    capsys.readouterr()
    assert main(["train", str(recipe), "--out", str(run), "--demos", str(demos), "--resume"]) == 0
    assert "expert 'prior' does not load into the recipe's network" in capsys.readouterr().out
    load_run(run)  # retrained: loads again
