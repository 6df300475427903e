"""The learned key feature (``failures.feature: learned``, ccdp/experts/key_encoder.py): its units, its
determinism, what it separates, and a run that trains and rolls out with it and no task code."""

from __future__ import annotations

import json

import pytest
import torch
import yaml

from tiny_runs import tiny_reach2d

from ccdp import keys
from ccdp.cli.parser import main
from ccdp.demos.dataset import record_demos
from ccdp.experts import Normalizer
from ccdp.experts.key_encoder import KeyEncoder, boundary, scaled_normalizer
from ccdp.policy.policy import CCDPPolicy
from ccdp.runs.loading import load_run
from ccdp.runs.normalizers import Normalizers
from ccdp.tasks import task_info
from ccdp.tasks.key_features import fit_key_encoder


def _clusters(n: int = 200, spread: float = 0.05, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    labels = torch.randint(3, (n,), generator=g)
    centres = torch.tensor([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])
    return centres[labels] + spread * torch.randn(n, 2, generator=g), labels


def test_the_boundary_lies_between_the_near_and_the_far_pairs():
    z, labels = _clusters()
    d = (z[:, None] - z[None]).square().sum(-1)
    same = labels[:, None] == labels[None]
    cut = boundary(z)
    assert d[same].max() < cut < d[~same].min()


def test_the_scaled_normalizer_puts_the_boundary_at_one():
    z, _ = _clusters(spread=0.2)
    normalized = scaled_normalizer(z).normalize(z)
    assert boundary(normalized) == pytest.approx(1.0, rel=1e-3)
    assert normalized.mean(0).abs().max() < 1e-4  # centred


@pytest.fixture(scope="module")
def reach2d_demos():
    data, _ = record_demos("reach2d", 60, seed=0, progress=False)
    return data


def _normalizers(demos) -> tuple[Normalizer, Normalizer]:
    low, high = (torch.as_tensor(b, dtype=torch.float32) for b in task_info("reach2d").action_bounds)
    return (Normalizer(low.shape[-1]).fit(torch.stack([low, high])),
            Normalizer(demos[keys.OBSERVATION].shape[-1]).fit(demos[keys.OBSERVATION]))


def test_one_seed_gives_one_encoder(reach2d_demos):
    action, observation = _normalizers(reach2d_demos)
    spec = {"steps": 50}
    codes = [fit_key_encoder(reach2d_demos, action, observation, spec, seed)(reach2d_demos[keys.ACTION_CHUNK])
             for seed in (3, 3, 4)]
    assert torch.equal(codes[0], codes[1])
    assert not torch.allclose(codes[0], codes[2])


def test_the_learned_feature_separates_the_demonstrated_goals(reach2d_demos):
    """Nearest-mode purity on held-out demonstrations: the encoder never saw their goal labels."""
    action, observation = _normalizers(reach2d_demos)
    encoder = fit_key_encoder(reach2d_demos, action, observation, {"steps": 600}, seed=0)
    heldout, _ = record_demos("reach2d", 40, seed=0, progress=False, first_episode=1000)
    z_train, z_test = encoder(reach2d_demos[keys.ACTION_CHUNK]), encoder(heldout[keys.ACTION_CHUNK])
    nearest = torch.cdist(z_test, z_train).argmin(1)
    purity = (reach2d_demos[keys.MODE][nearest] == heldout[keys.MODE]).float().mean()
    assert purity >= 0.9


def test_the_normalizers_of_a_learned_run_hold_its_encoder(reach2d_demos):
    bounds = task_info("reach2d").action_bounds
    fitted = Normalizers.fit(reach2d_demos, "learned", bounds, task="reach2d", encoder={"steps": 20, "dim": 3})
    assert isinstance(fitted.key_encoder, KeyEncoder) and fitted.key_feature.dim == 3
    plain = Normalizers.fit(reach2d_demos, "action", bounds, task="reach2d")
    assert plain.key_encoder is None
    empty = Normalizers.empty(2, 2, 3, chunk_dim=fitted.key_encoder.chunk_dim, encoder={"dim": 3})
    empty.load_state_dict(fitted.state_dict())
    chunks = reach2d_demos[keys.ACTION_CHUNK]
    assert torch.equal(empty.key_encoder(chunks), fitted.key_encoder(chunks))


def test_a_run_with_the_learned_feature_trains_and_remembers_its_codes(tmp_path):
    """ccdp_set on reach2d with ``feature: learned`` through the CLI: the policy writes z = E(chunk) and the
    failure memory records exactly those codes."""
    path = tiny_reach2d(tmp_path, "ccdp_set")
    cfg = yaml.safe_load(path.read_text())
    cfg["failures"].update(feature="learned", delta_z=1.0, encoder={"steps": 100})
    cfg["experts"]["recovery"]["data"].update(feature="learned", delta_z=1.0)
    path.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    assert main(["train", str(path), "--out", str(run)]) == 0
    assert main(["eval", str(run), "--episodes", "5", "--out", str(tmp_path / "r.json")]) == 0
    results = json.loads((tmp_path / "r.json").read_text())
    assert results["repeat_feature"] == "learned" and results["episodes"] == 5

    trained = load_run(run)
    policy = CCDPPolicy.from_run(run)
    encoder = trained.normalizers.key_encoder
    from ccdp.evaluate.rollout import make_eval_env

    env = make_eval_env(trained.recipe, 4, seed=0)
    rollout = env.rollout(3, policy, break_when_any_done=False)
    codes = rollout[keys.CHUNK_FEATURE]
    assert torch.allclose(codes, encoder(rollout[keys.ACTION_CHUNK]), atol=1e-6)
    failed = rollout["next", keys.FAILURE].squeeze(-1)
    assert failed[:, 0].any(), "some first attempt fails on reach2d's blocked goals"
    memory = rollout["next", *keys.FAILURE_FEATURES]
    for scene in torch.nonzero(failed[:, 0]).flatten().tolist():
        assert torch.allclose(memory[scene, 0, 0], codes[scene, 0], atol=1e-6)

    # deployment: the policy's own memory records the code of the chunk whose attempt failed (reach2d's chunk
    # is one waypoint, the action select_action returns)
    from tensordict import TensorDict

    policy.reset()
    observation = env.reset().select(*policy.in_keys, strict=False)
    action = policy.select_action(observation)
    policy.record_outcome(True)
    memory = TensorDict({}, batch_size=[4])
    policy.memory.fill(memory)
    assert memory[keys.FAILURE_MASK][:, 0].all()
    assert torch.allclose(memory[keys.FAILURE_FEATURES][:, 0], encoder(action.unsqueeze(1)), atol=1e-6)


def _set_spec(offset=None, feature="learned") -> dict:
    spec = {"type": "set_mlp", "conditions": ["failure_set"], "hidden": [16], "set_hidden": 8,
            "data": {"source": "recovery", "feature": feature, "delta_z": 1.0}}
    if offset is not None:
        spec["offset"] = offset
    return spec


SET_SHAPES = {"failure_set": (4, 2), "failure_set_mask": (4,)}


def test_a_set_expert_with_the_learned_feature_compares_in_the_codes_space(reach2d_demos):
    """offset: code feeds φ E(a^k) − z_i, both in the set's element range: zero where the noisy chunk's code is
    the failure's; the action-space offset (true) is refused for a code, and is no longer the default."""
    from ccdp.errors import RecipeError
    from ccdp.experts import build_expert

    action, observation = _normalizers(reach2d_demos)
    encoder = fit_key_encoder(reach2d_demos, action, observation, {"steps": 50}, seed=0)
    expert = build_expert(_set_spec("code"), action_shape=(1, 2), condition_shapes=SET_SHAPES)
    net = expert.core.net
    codes = encoder(reach2d_demos[keys.ACTION_CHUNK])
    expert.normalizers["failure_set"].fit(codes)
    expert.core.set_action_normalizer(action)
    chunks = reach2d_demos[keys.ACTION_CHUNK][:5]  # env units [5, 1, 2]
    noisy = action.normalize(chunks)  # what the denoiser reads
    with pytest.raises(RuntimeError, match="key encoder"):
        net.code_of(noisy)
    net.attach_key_encoder(encoder)
    element_range = expert.normalizers["failure_set"]
    expected = Normalizer.normalize(element_range, encoder(chunks))
    assert torch.allclose(net.code_of(noisy), expected, atol=1e-5)
    assert "_key_encoder" not in " ".join(expert.state_dict())  # the run's normalizers save the encoder

    assert build_expert(_set_spec(), action_shape=(1, 2), condition_shapes=SET_SHAPES).core.net.offset_kind is None
    action_expert = build_expert(_set_spec(feature="action"), action_shape=(1, 2), condition_shapes=SET_SHAPES)
    assert action_expert.core.net.offset_kind == "action"
    with pytest.raises(RecipeError, match="a learned key feature is a code") as err:
        build_expert(_set_spec(True), action_shape=(1, 2), condition_shapes=SET_SHAPES)
    assert err.value.key == "offset"
    with pytest.raises(RecipeError, match="offset: code reads the learned key feature") as err:
        build_expert(_set_spec("code", feature="action"), action_shape=(1, 2), condition_shapes=SET_SHAPES)
    assert err.value.key == "offset"
    mlp = {"type": "mlp", "conditions": ["failure"], "offset_from": "failure",
           "data": {"source": "recovery", "feature": "learned"}}
    with pytest.raises(RecipeError, match="a learned key feature is a code") as err:
        build_expert(mlp, action_shape=(1, 2), condition_shapes={"failure": (2,)})
    assert err.value.key == "offset_from"


def test_a_learned_run_with_the_code_offset_trains_and_loads_with_its_encoder(tmp_path, capsys):
    """ccdp_set on reach2d with feature: learned and offset: code through the CLI: the loaded run's set expert
    holds the run's own key encoder; offset: true with the learned feature is refused with exit 2."""
    path = tiny_reach2d(tmp_path, "ccdp_set")
    cfg = yaml.safe_load(path.read_text())
    cfg["failures"].update(feature="learned", delta_z=1.0, encoder={"steps": 100})
    cfg["experts"]["recovery"]["data"].update(feature="learned", delta_z=1.0)
    cfg["experts"]["recovery"]["offset"] = True
    path.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    capsys.readouterr()
    assert main(["train", str(path), "--out", str(run)]) == 2
    message = capsys.readouterr().err
    assert str(path) in message and "experts.recovery.offset" in message and "Traceback" not in message
    assert not run.exists()

    cfg["experts"]["recovery"]["offset"] = "code"
    path.write_text(yaml.safe_dump(cfg))
    assert main(["train", str(path), "--out", str(run)]) == 0
    assert main(["eval", str(run), "--episodes", "5", "--out", str(tmp_path / "r.json")]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["episodes"] == 5
    trained = load_run(run)
    net = trained.experts["recovery"].core.net
    assert net.offset_kind == "code" and net._key_encoder[0] is trained.normalizers.key_encoder
