"""One seed reproduces a training bit for bit: two trainings of one step per phase, from the same demos and
``train.seed``, write the same checkpoints for every expert type: the EMA weights, the raw weights and the
optimizer state (Adam's moments), the LR schedule and the generator."""

import copy

import pytest
import torch

from ccdp.config.load import load_recipe
from ccdp.demos.dataset import record_demos
from ccdp.train.loop import train_run

BASE = {"task": "reach2d", "seed": 0, "horizon": {"history": 0, "predict": 4, "execute": 2},
        "demos": {"episodes": 8},
        "experts": {"prior": {"type": "mlp", "conditions": [], "hidden": [16]},
                    "state": {"type": "mlp", "conditions": ["observation"], "hidden": [16]}},
        "graph": {"base": "prior", "terms": ["state"]},
        "diffusion": {"schedule": "cosine", "steps": 10}, "sampler": {"type": "ddim", "steps": 2},
        "train": {"steps": 1, "batch_size": 32, "lr": 1e-3},
        "eval": {"episodes": 2, "max_attempts": 2, "batch_size": 2}}
RECOVERY = {"source": "recovery", "states": 8, "actions_per_state": 4}
VARIANTS = {
    "mlp recovery": {"recovery": {"type": "mlp", "conditions": ["failure"], "hidden": [16], "data": RECOVERY}},
    # at the shipped set width and batch: the pooling's gather then has enough rows for a parallel backward
    "set_mlp recovery": {"recovery": {"type": "set_mlp", "conditions": ["failure_set"], "hidden": [16],
                                      "set_hidden": 128, "train": {"batch_size": 256},
                                      "data": {**RECOVERY, "set_size": 3, "sets_per_state": 2}}},
    "unet state": {"state": {"type": "unet", "conditions": ["observation"], "down_dims": [8, 16],
                             "time_embed": 8}},
}


def recipe_of(variant: str):
    cfg = copy.deepcopy(BASE)
    cfg["experts"].update(copy.deepcopy(VARIANTS[variant]))
    if "recovery" in cfg["experts"]:
        weight = {"value": 0.0, "after_failure": 1.0}
        term = ({"expert": "recovery", "weight": weight} if cfg["experts"]["recovery"]["type"] == "set_mlp"
                else {"expert": "recovery", "foreach": "failures"})
        cfg["graph"]["terms"] = ["state", term]
        cfg["failures"] = {"feature": "action", "delta_z": 0.3, "max_failures": 4}
    return load_recipe(cfg)


@pytest.fixture(scope="module")
def demos():
    data, _ = record_demos("reach2d", 8, seed=0, predict=4, execute=2, history=0, progress=False)
    return data


def assert_same(a, b, where: str) -> None:
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_two_one_step_trainings_write_identical_checkpoints(tmp_path, demos, variant):
    recipe = recipe_of(variant)
    runs = [tmp_path / "a", tmp_path / "b"]
    for run in runs:
        train_run(recipe, run, demos, progress=False, logger="none")
    names = sorted(p.name for p in (runs[0] / "experts").glob("*.pt"))
    assert names == sorted(p.name for p in (runs[1] / "experts").glob("*.pt")) and len(names) == len(recipe.networks())
    for name in names:
        a, b = (torch.load(run / "experts" / name, map_location="cpu", weights_only=True) for run in runs)
        state = a["train_state"]
        assert state["step"] == 1 and state["optimizer"]["state"], name  # one Adam step was taken and saved
        moments = [s["exp_avg"] for s in state["optimizer"]["state"].values()]
        assert any(bool(m.abs().sum() > 0) for m in moments), name  # the moments hold the step's gradients
        assert_same(a["train_state"], b["train_state"], f"{name}/train_state")
        assert_same(a["state_dict"], b["state_dict"], f"{name}/state_dict")


ISA_PROBE = """
import os, torch
import ccdp
print(os.environ.get("DNNL_MAX_CPU_ISA"), os.environ.get("ONEDNN_MAX_CPU_ISA"))
torch.manual_seed(0)
conv = torch.nn.Conv1d(64, 64, 3, padding=1)
y = conv(torch.randn(256, 64, 8))
y.square().sum().backward()
print(y.double().sum().item().hex(), conv.weight.grad.double().sum().item().hex())
"""


def _probe(**isa):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("DNNL_MAX_CPU_ISA", "ONEDNN_MAX_CPU_ISA")}
    done = subprocess.run([sys.executable, "-c", ISA_PROBE], env={**env, **isa, "OMP_NUM_THREADS": "1"},
                          capture_output=True, text=True, timeout=120, check=True)
    return done.stdout.splitlines()


def test_importing_ccdp_caps_onednn_at_avx2_unless_the_user_chose():
    """ccdp caps oneDNN (torch's CPU convolutions) at AVX2, so that a seed trains the same UNet on CPUs with
    and without AVX-512; imported after torch, the cap still holds at the first convolution (the bits equal
    those of a process started with the cap). A cap the user set, under either name, is left as it is."""
    capped, chosen = _probe(), _probe(DNNL_MAX_CPU_ISA="AVX2")
    assert capped[0] == "AVX2 None" and chosen[0] == "AVX2 None"
    assert capped[1] == chosen[1]
    assert _probe(ONEDNN_MAX_CPU_ISA="ALL")[0] == "None ALL"
    assert _probe(DNNL_MAX_CPU_ISA="ALL")[0] == "ALL None"
