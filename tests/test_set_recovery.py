"""The set-conditioned recovery expert (ccdp/experts/set_recovery.py) and its synthesized sets."""

from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.cli.parser import main
from ccdp.experts import build_expert

SLOTS, D = 4, 2
SHAPES = {"failure_set": (SLOTS * D,), "failure_set_mask": (SLOTS,), "observation": (3,)}

RECIPE = """\
task: reach2d
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
experts:
  prior: {type: mlp, conditions: [], hidden: [32, 32]}
  state: {type: mlp, conditions: [observation], hidden: [32, 32]}
  recovery:
    type: set_mlp
    conditions: [failure_set]
    hidden: [32, 32]
    set_hidden: 16
    data: {source: recovery, delta_z: 0.3, states: 30, actions_per_state: 8, set_size: 3}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}
failures: {feature: action, delta_z: 0.3, max_failures: 4}
sampler: {type: ddim, steps: 5}
train: {steps: 30, batch_size: 64}
demos: {episodes: 20}
eval: {episodes: 6, max_attempts: 3}
"""


def set_expert(**extra):
    torch.manual_seed(0)
    return build_expert({"type": "set_mlp", "conditions": ["failure_set", "observation"], "hidden": [16, 16],
                         "set_hidden": 8, **extra}, action_shape=(1, D), condition_shapes=SHAPES)


def call(expert, members, mask, obs, a, t):
    td = TensorDict({keys.NOISY_ACTION: a, keys.TIMESTEP: t, keys.FAILURE_FEATURES: members,
                     keys.FAILURE_MASK: mask, keys.OBSERVATION: obs}, batch_size=[a.shape[0]])
    with torch.no_grad():
        return expert(td)[keys.EPS]


def inputs(batch=5):
    g = torch.Generator().manual_seed(1)
    members = torch.randn(batch, SLOTS, D, generator=g)
    mask = torch.tensor([[True, True, True, False]] * batch)
    return members, mask, torch.randn(batch, 3, generator=g), torch.randn(batch, 1, D, generator=g), \
        torch.randint(0, 100, (batch,), generator=g)


def test_set_expert_is_permutation_invariant():
    expert = set_expert()
    members, mask, obs, a, t = inputs()
    perm = torch.tensor([2, 0, 1, 3])
    torch.testing.assert_close(call(expert, members, mask, obs, a, t),
                               call(expert, members[:, perm], mask[:, perm], obs, a, t))


def test_empty_slots_do_not_reach_the_output():
    expert = set_expert()
    members, mask, obs, a, t = inputs()
    garbage = members.clone()
    garbage[:, 3] = 1e3  # an empty slot's content is never read
    torch.testing.assert_close(call(expert, members, mask, obs, a, t), call(expert, garbage, mask, obs, a, t))
    empty = torch.zeros_like(mask)
    assert torch.isfinite(call(expert, members, empty, obs, a, t)).all()  # no failure: still a finite ε
    assert not torch.allclose(call(expert, members, mask, obs, a, t), call(expert, members, empty, obs, a, t))


def dense_pooled(net, a, t, members, mask):
    """The pooling written out directly: φ on every slot of [z_i, a − z_i, emb(t)], masked max and mean."""
    batch = a.shape[0]
    z = members.reshape(batch, net.slots, net.element_dim)
    offset = a.reshape(batch, 1, -1) - (z * net.offset_scale + net.offset_shift)
    emb = net.time_embedding(t).unsqueeze(1).expand(batch, net.slots, -1)
    code = net.phi(torch.cat([z, offset, emb], dim=-1))
    filled = mask.reshape(batch, net.slots, 1) > 0
    count = filled.sum(1)
    largest = torch.where(count > 0, code.masked_fill(~filled, -torch.inf).amax(1), 0.0)
    mean = (code * filled).sum(1) / count.clamp(min=1)
    return torch.cat([largest, mean, count / net.slots], dim=-1)


def test_pooling_over_filled_slots_equals_the_dense_form_and_its_gradients():
    net = set_expert().core.net
    members, _, _, a, t = inputs(batch=6)
    mask = torch.tensor([[1, 1, 1, 0], [0, 1, 0, 1], [0, 0, 0, 0], [1, 1, 1, 1], [0, 0, 1, 0], [1, 0, 0, 0]])
    members, a = members.reshape(6, -1).requires_grad_(), a.requires_grad_()
    fast, dense = net.pooled(a, t, members, mask), dense_pooled(net, a, t, members, mask)
    torch.testing.assert_close(fast, dense)
    assert (fast[2] == 0).all()  # an empty memory pools to zeros, as the dense form does
    grads = [torch.autograd.grad(out.square().sum(), [a, members, *net.phi.parameters()]) for out in (fast, dense)]
    for g_fast, g_dense in zip(*grads):
        torch.testing.assert_close(g_fast, g_dense)


def set_unet(**extra):
    torch.manual_seed(0)
    return build_expert({"type": "set_unet", "conditions": ["failure_set", "observation"], "down_dims": [8, 16],
                         "kernel_size": 3, "set_hidden": 8, **extra}, action_shape=(4, D), condition_shapes=SHAPES)


def unet_inputs(batch=5):
    members, mask, obs, _, t = inputs(batch)
    return members, mask, obs, torch.randn(batch, 4, D, generator=torch.Generator().manual_seed(2)), t


def test_set_unet_is_permutation_invariant_and_ignores_empty_slots():
    from ccdp.experts.unet import UNetDenoiser

    expert = set_unet(offset=False)
    assert isinstance(expert.core.net.trunk, UNetDenoiser)
    members, mask, obs, a, t = unet_inputs()
    out = call(expert, members, mask, obs, a, t)
    assert out.shape == a.shape and torch.isfinite(out).all()
    perm = torch.tensor([2, 0, 1, 3])  # the mean pools in another order: equal up to float rounding
    torch.testing.assert_close(out, call(expert, members[:, perm], mask[:, perm], obs, a, t), atol=1e-4, rtol=1e-4)
    garbage = members.clone()
    garbage[:, 3] = 1e3
    torch.testing.assert_close(out, call(expert, garbage, mask, obs, a, t))
    assert not torch.allclose(out, call(expert, members, torch.zeros_like(mask), obs, a, t))


def test_set_unet_zero_init_starts_at_zero_and_bad_keys_are_refused():
    from ccdp.errors import RecipeError

    members, mask, obs, a, t = unet_inputs()
    assert (call(set_unet(offset=False, zero_init=True), members, mask, obs, a, t) == 0).all()
    with pytest.raises(RecipeError, match="hidden") as err:
        set_unet(hidden=[16])  # an MLP key
    assert err.value.key == "hidden"
    with pytest.raises(RecipeError, match="does not divide") as err:
        set_unet(n_groups=3)
    assert err.value.key == "n_groups"


def test_set_expert_conditions_must_start_with_the_failure_set():
    from ccdp.errors import RecipeError

    with pytest.raises(RecipeError, match="failure_set"):
        build_expert({"type": "set_mlp", "conditions": ["observation"]}, action_shape=(1, D), condition_shapes=SHAPES)


@pytest.mark.parametrize("edit, key", [
    (lambda r: r.replace(", set_size: 3}", "}"), "experts.recovery.data.set_size"),
    (lambda r: r.replace("set_size: 3", "set_size: 5"), "experts.recovery.data.set_size"),
    (lambda r: r.replace("type: set_mlp\n    conditions: [failure_set]\n    hidden: [32, 32]\n    set_hidden: 16",
                         "type: mlp\n    conditions: [failure]\n    hidden: [32, 32]"), "experts.recovery.data.set_size"),
])
def test_set_recipe_errors_name_the_key(tmp_path, capsys, edit, key):
    path = tmp_path / "bad.yaml"
    path.write_text(edit(RECIPE))
    assert main(["recipe", "check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f": {key}: " in err[0], err


def test_set_recipe_runs_and_its_rows_avoid_every_member(tmp_path):
    """``ccdp run`` on the README-style recipe; the synthesized rows keep only actions far from the whole set."""
    path = tmp_path / "set.yaml"
    path.write_text(RECIPE)
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert json.loads((out / "results.json").read_text())["episodes"] == 6
    record = json.loads((out / "recovery" / "recovery.json").read_text())
    stats = record["sources"][0]

    from ccdp.tasks.key_features import feature_normalizer
    from ccdp.train.recovery import synthesize_sets
    from ccdp.runs.loading import load_run

    trained = load_run(out)
    from ccdp.demos.dataset import load_demos

    demos, _ = load_demos(out / "demos")
    source = trained.recipe.experts["recovery"]["data"]
    from ccdp.diffusion import build_sampler, build_schedule

    sampler = build_sampler(trained.recipe.sampler, build_schedule(trained.recipe.diffusion))
    seeds = trained.recipe.plan.networks["recovery"].seeds  # the training's seeds (ccdp.config.seeds)
    rows, _ = synthesize_sets(trained.experts, source, demos, feature="action",
                              action_normalizer=trained.normalizers.action,
                              observation_normalizer=trained.normalizers.observation, sampler=sampler,
                              action_shape=trained.recipe.action_shape,
                              generator=torch.Generator().manual_seed(seeds.synthesis(0)))  # the training's draw
    norm = feature_normalizer("action", demos, trained.normalizers.action)
    z_members = norm.normalize(rows[keys.FAILURE_FEATURES])  # [M, slots, d_z]
    z_action = norm.normalize(trained.normalizers.action.unnormalize(rows["action"]).flatten(1))
    gap = (z_members - z_action.unsqueeze(1)).square().sum(-1)
    mask = rows[keys.FAILURE_MASK]
    assert mask.any(-1).all() and (mask.sum(-1) <= 3).all()
    assert (gap[mask] > 0.3).all()  # every kept action is further than δ_z from every member of its set

    # the recorded statistics against what they count. rows: the rows the training's own synthesis draw gives
    # (synthesized again above) — catches a count of candidates or of kept pairs recorded as the rows
    assert stats["rows"] == rows.batch_size[0]
    # mean_set_size: the members the sets actually hold (each of the S·T sets has `size` members, the other A - size
    # actions are candidates) — catches sets built one larger or smaller than the recorded size ...
    S, A, T, K = source["states"], source["actions_per_state"], source["sets_per_state"], source["set_size"]
    assert stats["candidate_rows"] == S * T * A - round(stats["mean_set_size"] * S * T)
    # ... and the size drawn from U{1 … K}: mean (K + 1) / 2, within 4 standard errors (sd² = (K² − 1) / 12) of
    # S·T = 240 draws — catches sizes drawn from {0 … K−1} (mean 1) or {1 … K−1} (mean 1.5)
    assert abs(stats["mean_set_size"] - (K + 1) / 2) < 4 * ((K * K - 1) / 12 / (S * T)) ** 0.5
    # near_failure_recovery: the hole check's own draw (seed NAME/check; 256 of the rows' sets) sampled again from
    # the trained recovery expert and judged by hand: the share of samples within δ_z of some member of their set —
    # catches the prior's share recorded as the recovery's, or "near" judged against padding slots or one member only
    g = torch.Generator().manual_seed(seeds.check)
    pick = torch.randint(rows.batch_size[0], (min(256, rows.batch_size[0]),), generator=g)
    td = TensorDict({keys.FAILURE_FEATURES: rows[keys.FAILURE_FEATURES][pick], keys.FAILURE_MASK: mask[pick],
                     keys.OBSERVATION: rows[keys.OBSERVATION][pick]}, batch_size=[pick.numel()])
    samples = sampler.sample(trained.experts["recovery"], td, trained.recipe.action_shape, generator=g)
    z_samples = norm.normalize(trained.normalizers.action.unnormalize(samples).flatten(1))
    near = 0
    for z, members, filled in zip(z_samples, z_members[pick], mask[pick]):
        near += any(float((z - m).square().sum()) < source["delta_z"] for m in members[filled])
    assert record["check"]["samples"] == pick.numel()
    assert record["check"]["near_failure_recovery"] == pytest.approx(near / pick.numel(), abs=1e-9)
