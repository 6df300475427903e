"""``--device cpu | cuda | cuda:N`` (docs/usage.md, "Devices, processes, training logs"): bad input exits 2,
nothing is pinned to the CPU, a run trained on one device loads on another. The CUDA test runs where CUDA is
present and is skipped elsewhere."""

import copy
import json

import pytest
import torch

from ccdp.cli.parser import main
from ccdp.errors import CCDPError
from ccdp.experts import build_expert
from ccdp.util.files import safe_load
from ccdp.policy.policy import CCDPPolicy
from ccdp.runs.loading import build_networks, load_run
from ccdp.config.load import load_recipe
from ccdp.tasks import make_env
from tiny_runs import tiny_reach2d

CUDA = torch.cuda.is_available()


def _commands(tmp_path, device: str) -> list[list[str]]:
    recipe = str(tiny_reach2d(tmp_path))
    return [["train", recipe, "--out", str(tmp_path / "run"), "--device", device],
            ["eval", str(tmp_path / "run"), "--episodes", "2", "--out", str(tmp_path / "r.json"), "--device", device],
            ["run", recipe, "--out", str(tmp_path / "run"), "--device", device],
            ["reproduce", "--out", str(tmp_path / "rep"), "--tasks", "reach2d", "--device", device]]


@pytest.mark.parametrize("device", ["gpu", "cuda:x", "cpu:1", ""])
def test_an_invalid_device_exits_2_with_one_clear_line(tmp_path, capsys, device):
    for args in _commands(tmp_path, device):
        assert main(args) == 2, args
        assert capsys.readouterr().err.strip() == f"error: --device: must be cpu, cuda or cuda:N, got {device!r}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dp.yaml"]  # nothing written


@pytest.mark.skipif(CUDA, reason="this machine has CUDA")
@pytest.mark.parametrize("device", ["cuda", "cuda:0", "cuda:3"])
def test_cuda_without_cuda_exits_2_and_says_so(tmp_path, capsys, device):
    for args in _commands(tmp_path, device):
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert err.startswith(f"error: --device {device}: CUDA is not available here") and "--device cpu" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dp.yaml"]


def test_from_run_refuses_a_bad_device_before_reading_anything(tmp_path):
    with pytest.raises(CCDPError, match="device: must be cpu, cuda or cuda:N, got 'tpu'"):
        CCDPPolicy.from_run(tmp_path / "no_such_run", device="tpu")


def test_the_residual_base_follows_its_expert_and_is_shared_by_copies():
    """The base sits outside the module tree (not trained, not saved with the residual expert), yet ``.to()``
    reaches it, and a deep copy (the EMA) holds the same frozen base instead of a copy of it."""
    shape = (1, 2)
    prior = build_expert({"type": "mlp", "conditions": [], "hidden": [16]}, action_shape=shape, condition_shapes={})
    recovery = build_expert({"type": "mlp", "conditions": ["failure"], "hidden": [16], "zero_init": True},
                            action_shape=shape, condition_shapes={"failure": (2,)})
    recovery.core.set_residual_base(prior.core)
    ema = copy.deepcopy(recovery)
    assert ema.core.residual_base is prior.core and ema.net is not recovery.net
    assert not any(k.startswith("module.core._residual_base") for k in recovery.state_dict())
    recovery.to(torch.float64)
    assert {p.dtype for p in prior.parameters()} == {torch.float64}
    recovery.to("meta")  # a device move without a GPU: every tensor of the base moves too
    assert {t.device.type for t in (*prior.parameters(), *prior.buffers())} == {"meta"}


def test_a_recipes_residual_expert_moves_with_its_base(tmp_path):
    experts = build_networks(load_recipe(tiny_reach2d(tmp_path, "ccdp", residual=True)))
    assert experts["recovery"].core.residual_base is experts["prior"].core
    experts["recovery"].to("meta")
    assert {p.device.type for p in experts["prior"].parameters()} == {"meta"}


@pytest.mark.skipif(not CUDA, reason="needs CUDA")
def test_a_run_trained_on_cuda_evaluates_there_and_loads_on_the_cpu(tmp_path):
    """Train a tiny CCDP (residual recovery expert, recovery synthesis) on cuda, evaluate it there (one process
    and two workers), then load it on the CPU: the CLI, the checkpoints and the deployment API."""
    run = tmp_path / "run"
    recipe = str(tiny_reach2d(tmp_path, "ccdp", residual=True))
    assert main(["train", recipe, "--out", str(run), "--device", "cuda"]) == 0
    for ckpt in (run / "experts").glob("*.pt"):  # read onto the CPU, whatever device they were saved from
        assert {t.device.type for t in safe_load(ckpt)["state_dict"].values()} == {"cpu"}
    outs = {}
    for name, extra in (("cuda", ["--device", "cuda"]), ("cuda_again", ["--device", "cuda"]),
                        ("cuda_workers", ["--device", "cuda", "--workers", "2"]), ("cpu", ["--device", "cpu"])):
        outs[name] = tmp_path / f"{name}.json"
        assert main(["eval", str(run), "--episodes", "4", "--out", str(outs[name]), *extra]) == 0
    cuda = outs["cuda"].read_text()
    assert outs["cuda_again"].read_text() == cuda  # seeded on the GPU
    assert outs["cuda_workers"].read_text() == cuda
    cpu = json.loads(outs["cpu"].read_text())
    assert cpu["episodes"] == 4 and cpu["scenarios"] == json.loads(cuda)["scenarios"]

    on_cpu = load_run(run, device="cpu")
    assert {p.device.type for e in on_cpu.experts.values() for p in e.parameters()} == {"cpu"}
    for device in ("cuda", "cpu"):
        policy = CCDPPolicy.from_run(run, device=device)
        assert {t.device.type for t in (*policy.parameters(), *policy.buffers())} == {device}
        assert policy.generator.device.type == device
        env = make_env("reach2d", batch_size=3, split="val")
        policy.reset()
        action = policy.select_action(env.reset())  # a CPU observation: the policy moves it to its device
        assert action.shape == (3, 2) and action.device.type == device
        policy.record_outcome(failed=torch.tensor([True, False, True]))
        memory = policy.memory.fill(env.reset().to(device))
        assert memory["failures", "mask"].device.type == device and int(memory["failures", "mask"].sum()) == 2
