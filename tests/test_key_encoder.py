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
