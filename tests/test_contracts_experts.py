"""Contracts of experts: README-style plugin experts train, save, load and evaluate; the MLP's
``offset_from`` works in one space; ``train.seed`` seeds every expert's initialization."""

import json
import textwrap

import pytest
import torch
import yaml

from ccdp.cli.parser import main
from ccdp.experts import Normalizer, build_expert
from ccdp.config.load import load_recipe
from ccdp.runs.loading import build_networks

# The README's "New expert types": a factory (spec, action_shape, condition_shapes) -> Expert(net, conditions=[...])
# around a plain nn.Module — no normalizers, no shapes passed.
README_PLUGIN = textwrap.dedent('''
    import torch
    from torch import nn
    from ccdp.experts import Expert, register_expert


    class Linear(nn.Module):
        def __init__(self, width, extra):
            super().__init__()
            self.linear = nn.Linear(width + 1 + extra, width)

        def forward(self, noisy_action, t, *conditions):
            b = noisy_action.shape[0]
            x = torch.cat([noisy_action.reshape(b, -1), t.reshape(b, 1).float() / 10, *conditions], dim=-1)
            return self.linear(x).reshape(noisy_action.shape)


    @register_expert("readme_linear")
    def build(spec, action_shape, condition_shapes):
        extra = sum(int(torch.Size(condition_shapes[c]).numel()) for c in spec["conditions"])
        return Expert(Linear(action_shape[0] * action_shape[1], extra), conditions=spec["conditions"])
''')


def tiny_recipe(path, **changes):
    cfg = {"task": "reach2d", "seed": 0, "horizon": {"history": 0, "predict": 1, "execute": 1},
           "demos": {"episodes": 6},
           "experts": {"policy": {"type": "mlp", "conditions": ["observation"], "hidden": [16]}},
           "graph": "policy", "diffusion": {"schedule": "cosine", "steps": 10}, "sampler": {"type": "ddim", "steps": 2},
           "train": {"steps": 12, "batch_size": 16, "lr": 1e-3},
           "eval": {"episodes": 3, "max_attempts": 2, "batch_size": 3}}
    cfg.update(changes)
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_readme_plugin_expert_trains_saves_loads_and_evaluates(tmp_path, monkeypatch, capsys):
    (tmp_path / "readme_plugin_mod.py").write_text(README_PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    recipe = tiny_recipe(tmp_path / "plugin.yaml", plugins=["readme_plugin_mod"],
                         experts={"policy": {"type": "readme_linear", "conditions": ["observation"]}})
    assert main(["run", str(recipe), "--out", str(tmp_path / "run")]) == 0, capsys.readouterr().err
    result = json.loads((tmp_path / "run" / "results.json").read_text())
    assert result["episodes"] == 3
    # the plugin's episodes rolled out again and judged from the physics (each episode's last attempt ended within
    # GOAL_RADIUS of a goal its scenario left open) — catches a success rate that is not this expert's rollout
    # (e.g. read off the wrong frame, or from a policy that skipped the plugin network)
    from ccdp import keys
    from ccdp.evaluate.rollout import collect_episodes, make_eval_env, policy_seed
    from ccdp.policy.assembly import build_policy
    from ccdp.runs.loading import load_run
    from ccdp.tasks.reach2d import GOAL_RADIUS, GOALS

    run = load_run(tmp_path / "run")
    env = make_eval_env(run.recipe, 3, seed=0, split="test")
    batch = collect_episodes(env, build_policy(run, seed=policy_seed(0, "test")), 2)  # eval.max_attempts: 2
    env.close()
    done = batch["next", "done"].reshape(3, -1)
    solved = []
    for b in range(3):
        end = int(done[b].nonzero()[0]) if done[b].any() else done.shape[1] - 1
        position = batch["next", keys.FINAL_STATE][b, end].double()
        open_goals = torch.tensor(GOALS)[~torch.tensor(result["scenarios"][b]["blocked"]).bool()]
        solved.append(bool(((open_goals - position).norm(dim=-1) < GOAL_RADIUS).any()))
        assert result["attempts"][b] == int(batch["next", keys.ATTEMPT].reshape(3, -1)[b, end])
    assert result["successes"] == solved and result["success_rate"] == pytest.approx(sum(solved) / 3, abs=1e-6)
    # and its repeats by hand: attempts after a failure whose action lies within δ_z of one that failed before
    z = run.normalizers.key_feature.normalize(batch[keys.ACTION_CHUNK].flatten(-2))  # failures.feature: action
    attempt, failed = batch["next", keys.ATTEMPT].reshape(3, -1), batch["next", keys.FAILURE].reshape(3, -1)
    after_failure = repeats = 0
    for b in range(3):
        end = int(done[b].nonzero()[0]) if done[b].any() else done.shape[1] - 1
        recorded = []
        for t in range(end + 1):
            if attempt[b, t] <= (attempt[b, t - 1] if t else 0):
                continue
            if recorded:
                after_failure += 1
                repeats += any(float((z[b, t] - f).square().sum()) < result["delta_z"] for f in recorded)
            if failed[b, t]:
                recorded.append(z[b, t])
    assert result["repeat_failure_rate"] == pytest.approx(repeats / max(after_failure, 1), abs=1e-9)
    # the normalizer it was given was fitted and travels in its checkpoint
    state = torch.load(tmp_path / "run" / "experts" / "policy.pt", weights_only=True)["state_dict"]
    low = [v for k, v in state.items() if k.endswith("normalizers.observation.low")]
    assert low and not torch.equal(low[0], -torch.ones_like(low[0]))
    out = tmp_path / "again.json"
    assert main(["eval", str(tmp_path / "run"), "--episodes", "3", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["attempts"] == result["attempts"]


def test_offset_is_zero_when_the_noisy_action_is_the_failure():
    L, D = 2, 2
    expert = build_expert({"type": "mlp", "conditions": ["failure"], "hidden": [8], "offset_from": "failure"},
                          action_shape=(L, D), condition_shapes={"failure": (L * D,)})
    action = Normalizer(D).fit(torch.tensor([[-20.0, -20.0], [20.0, 20.0]]))  # env bounds
    expert.normalizers["failure"].fit(torch.tensor([[-1.0, -0.5, 0.0, 0.2], [1.0, 0.5, 2.0, 0.4]]))  # ~20x tighter
    expert.core.set_action_normalizer(action)
    chunks = torch.tensor([[[0.3, -0.4], [1.5, 0.25]], [[-1.0, 0.5], [0.0, 0.3]]])  # env units [B, L, D]
    noisy = action.normalize(chunks)  # what the net receives as a^k
    z = expert.core.condition_input("failure", chunks.reshape(2, -1), None, 2, noisy, "recovery")
    offset = expert.net.offset(noisy.reshape(2, -1), z)
    torch.testing.assert_close(offset, torch.zeros(2, L * D), atol=1e-6, rtol=0)
    other = expert.net.offset(action.normalize(chunks + 1.0).reshape(2, -1), z)  # 1 env unit away on every axis
    torch.testing.assert_close(other, torch.full((2, L * D), 2 / 40), atol=1e-6, rtol=0)  # in action units


def test_offset_space_survives_save_and_load():
    spec = {"type": "mlp", "conditions": ["failure"], "hidden": [8], "offset_from": "failure"}
    a = build_expert(spec, action_shape=(1, 2), condition_shapes={"failure": (2,)})
    a.normalizers["failure"].fit(torch.tensor([[0.0, 0.0], [0.1, 0.2]]))
    a.core.set_action_normalizer(Normalizer(2).fit(torch.tensor([[-3.0, -3.0], [3.0, 3.0]])))
    b = build_expert(spec, action_shape=(1, 2), condition_shapes={"failure": (2,)})
    b.load_state_dict(a.state_dict())
    torch.testing.assert_close(b.net.offset_scale, a.net.offset_scale)
    assert not torch.equal(b.net.offset_scale, torch.ones(2))


def shared_recipe(seed):
    return load_recipe({"task": "reach2d", "experts": {
        "prior": {"type": "mlp", "conditions": [], "hidden": [8]},
        "state": {"type": "mlp", "conditions": ["observation"], "hidden": [8]}},
        "graph": {"base": "prior", "terms": ["state"]}, "train": {"steps": 5, "seed": seed}})


def test_train_seed_seeds_every_experts_initialization():
    s0, s0_again, s1 = (build_networks(shared_recipe(seed)) for seed in (0, 0, 1))
    for name in ("prior", "state"):
        a, b, c = (n[name].state_dict() for n in (s0, s0_again, s1))
        assert all(torch.equal(a[k], b[k]) for k in a), name  # same seed: identical
        weights = [k for k in a if k.endswith("weight")]
        assert any(not torch.equal(a[k], c[k]) for k in weights), name  # another seed: different
    # two experts of one run do not start from the same draw
    assert not torch.equal(s0["prior"].net.layers[0].weight[:, :2], s0["state"].net.layers[0].weight[:, :2])
    before = torch.random.get_rng_state()
    build_networks(shared_recipe(0))
    assert torch.equal(torch.random.get_rng_state(), before)  # the global RNG is left alone
