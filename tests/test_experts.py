"""Experts: normalizer, Expert / ExpertView semantics, null conditions, registry, MLP and UNet."""

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from ccdp import keys
from ccdp.errors import DataError, RecipeError
from ccdp.experts import (
    Expert,
    ExpertView,
    Normalizer,
    build_expert,
    build_experts,
    register_expert,
    registered_experts,
)

TINY = {"hidden": [16, 16], "time_embed": 8}


def make_td(batch, action_shape, **conditions):
    gen = torch.Generator().manual_seed(0)
    data = {
        keys.NOISY_ACTION: torch.randn(batch, *action_shape, generator=gen),
        keys.TIMESTEP: torch.randint(0, 100, (batch,), generator=gen),
        **conditions,
    }
    return TensorDict(data, batch_size=[batch])


class Recorder(nn.Module):
    """A net that records what it receives and returns ε = noisy · (1 + Σ conditions)."""

    def __init__(self):
        super().__init__()
        self.scale = nn.Parameter(torch.ones(()))
        self.received = None

    def forward(self, noisy, t, *conditions):
        self.received = (noisy, t, conditions)
        total = sum(c.sum(-1) for c in conditions) if conditions else torch.zeros(noisy.shape[0])
        return noisy * self.scale * (1 + total)[:, None, None]


# --------------------------------------------------------------------------- normalizer


def test_normalizer_identity_until_fitted():
    norm = Normalizer(3)
    x = torch.randn(5, 3)
    torch.testing.assert_close(norm.normalize(x), x)
    torch.testing.assert_close(norm.unnormalize(x), x)


def test_normalizer_fit_reduces_leading_dims_and_round_trips():
    gen = torch.Generator().manual_seed(1)
    data = torch.randn(7, 4, 3, generator=gen) * torch.tensor([1.0, 10.0, 0.1]) + torch.tensor([0.0, 5.0, -2.0])
    norm = Normalizer(3).fit(data)
    flat = data.reshape(-1, 3)
    assert torch.equal(norm.low, flat.min(0).values) and torch.equal(norm.high, flat.max(0).values)
    z = norm.normalize(data)
    assert z.min().item() == pytest.approx(-1.0, abs=1e-6) and z.max().item() == pytest.approx(1.0, abs=1e-6)
    for d in range(3):
        assert z[..., d].min().item() == pytest.approx(-1.0, abs=1e-6)
        assert z[..., d].max().item() == pytest.approx(1.0, abs=1e-6)
    torch.testing.assert_close(norm.unnormalize(z), data, atol=1e-5, rtol=1e-6)


def test_normalizer_constant_dimension_maps_to_zero():
    data = torch.tensor([[1.0, 3.0], [2.0, 3.0], [4.0, 3.0]])
    norm = Normalizer(2).fit(data)
    z = norm.normalize(data)
    assert torch.equal(z[:, 1], torch.zeros(3))
    assert torch.isfinite(z).all()
    torch.testing.assert_close(norm.unnormalize(z), data)


def test_normalizer_state_dict_round_trip():
    norm = Normalizer(2).fit(torch.tensor([[0.0, -4.0], [2.0, 4.0]]))
    state = norm.state_dict()
    assert set(state) == {"low", "high"}
    fresh = Normalizer(2)
    fresh.load_state_dict(state)
    x = torch.tensor([[1.0, 0.0]])
    assert torch.equal(fresh.normalize(x), torch.tensor([[0.0, 0.0]]))


@pytest.mark.parametrize(
    "data", [torch.randn(4, 3), torch.empty(0, 2), torch.tensor([[0.0, float("nan")]])], ids=["dim", "empty", "nan"]
)
def test_normalizer_rejects_bad_data(data):
    with pytest.raises(DataError):
        Normalizer(2).fit(data)


# --------------------------------------------------------------------------- Expert


def test_expert_keys_order_flattening_and_normalization():
    net = Recorder()
    expert = Expert(net, ["observation", "history"], condition_shapes={"observation": (2,), "history": (2, 3)})
    assert expert.in_keys == [keys.NOISY_ACTION, keys.TIMESTEP, keys.OBSERVATION, keys.HISTORY]
    assert expert.out_keys == [keys.EPS]
    expert.normalizers["observation"].fit(torch.tensor([[0.0, 0.0], [4.0, 2.0]]))
    obs = torch.tensor([[2.0, 2.0], [4.0, 0.0]])
    hist = torch.arange(12.0).reshape(2, 2, 3)
    td = make_td(2, (3, 2), observation=obs, history=hist)
    out = expert(td)[keys.EPS]
    _, t, (c_obs, c_hist) = net.received
    assert torch.equal(c_obs, torch.tensor([[0.0, 1.0], [1.0, -1.0]]))  # normalized to [-1, 1]
    assert torch.equal(c_hist, hist.reshape(2, 6))  # flattened, identity normalizer
    assert torch.equal(t, td[keys.TIMESTEP])
    direct = expert.predict(td[keys.NOISY_ACTION], td[keys.TIMESTEP], {"observation": obs, "history": hist})
    assert torch.equal(out, direct)


def test_expert_predict_supports_leading_batch_dims_and_scalar_t():
    expert = build_expert({"type": "mlp", "conditions": ["observation"], **TINY}, action_shape=(2, 3),
                          condition_shapes={"observation": (4,)})
    noisy = torch.randn(3, 5, 2, 3)
    obs = torch.randn(3, 5, 4)
    t = torch.full((3, 5), 7)
    eps = expert.predict(noisy, t, {"observation": obs})
    assert eps.shape == noisy.shape
    flat = expert.predict(noisy.reshape(15, 2, 3), torch.tensor(7), {"observation": obs.reshape(15, 4)})
    torch.testing.assert_close(eps.reshape(15, 2, 3), flat, atol=1e-6, rtol=0)


def test_missing_condition_of_non_nullable_expert_raises():
    expert = Expert(Recorder(), ["observation"], condition_shapes={"observation": (2,)}, name="state")
    with pytest.raises(KeyError, match="'state' needs condition 'observation'"):
        expert.predict(torch.randn(2, 1, 2), torch.zeros(2, dtype=torch.long), {})


def test_nullable_expert_gets_presence_flags_and_zeros_for_null():
    net = Recorder()
    expert = Expert(net, ["observation", "failure"], condition_shapes={"observation": (2,), "failure": (3,)},
                    nullable=True)
    obs = torch.tensor([[0.5, -0.5], [0.25, 0.75]])
    expert.predict(torch.randn(2, 1, 2), torch.zeros(2, dtype=torch.long), {"observation": obs, "failure": None})
    _, _, (c_obs, c_fail) = net.received
    assert torch.equal(c_obs, torch.tensor([[0.5, -0.5, 1.0], [0.25, 0.75, 1.0]]))
    assert torch.equal(c_fail, torch.zeros(2, 4))
    # per-sample null mask (training-time condition dropout): NaN in a dropped sample does not leak
    obs_nan = obs.clone()
    obs_nan[1] = float("nan")
    mask = {"observation": torch.tensor([False, True])}
    expert.predict(torch.randn(2, 1, 2), torch.zeros(2, dtype=torch.long), {"observation": obs_nan}, null_mask=mask)
    _, _, (c_obs, c_fail) = net.received
    assert torch.equal(c_obs, torch.tensor([[0.5, -0.5, 1.0], [0.0, 0.0, 0.0]]))
    assert torch.equal(c_fail, torch.zeros(2, 4))


def test_nullable_mlp_is_built_with_presence_inputs():
    plain = build_expert({"type": "mlp", "conditions": ["failure"], **TINY}, action_shape=(1, 2),
                         condition_shapes={"failure": (5,)})
    nullable = build_expert({"type": "mlp", "conditions": ["failure"], "condition_dropout": 0.2, **TINY},
                            action_shape=(1, 2), condition_shapes={"failure": (5,)})
    assert not plain.nullable and nullable.nullable and nullable.condition_dropout == 0.2
    assert nullable.net.layers[0].in_features == plain.net.layers[0].in_features + 1
    td = make_td(3, (1, 2))  # no failure key: null
    assert nullable(td)[keys.EPS].shape == (3, 1, 2)


def test_sample_null_mask_rate_and_determinism():
    expert = build_expert({"type": "mlp", "conditions": ["observation", "failure"], "condition_dropout": 0.25,
                           **TINY}, action_shape=(1, 2), condition_shapes={"observation": (2,), "failure": (2,)})
    a = expert.sample_null_mask(4000, generator=torch.Generator().manual_seed(3))
    b = expert.sample_null_mask(4000, generator=torch.Generator().manual_seed(3))
    assert set(a) == {"observation", "failure"}
    assert all(torch.equal(a[c], b[c]) for c in a)
    assert abs(a["observation"].float().mean().item() - 0.25) < 0.03
    assert not torch.equal(a["observation"], a["failure"])


# --------------------------------------------------------------------------- ExpertView


def shared_net():
    return build_expert({"type": "mlp", "conditions": ["observation", "failure"], "condition_dropout": 0.2, **TINY},
                        action_shape=(2, 2), condition_shapes={"observation": (3,), "failure": (4,)}, name="net")


def test_expert_view_shares_parameters_and_nulls_other_conditions():
    net = shared_net()
    prior = ExpertView(net, [], name="prior")
    recovery = ExpertView(net, ["failure"], name="recovery")
    assert {id(p) for p in recovery.parameters()} == {id(p) for p in net.parameters()}
    assert recovery.in_keys == [keys.NOISY_ACTION, keys.TIMESTEP, keys.FAILURE_CONDITION]
    assert prior.in_keys == [keys.NOISY_ACTION, keys.TIMESTEP]
    gen = torch.Generator().manual_seed(0)
    noisy, t = torch.randn(4, 2, 2, generator=gen), torch.randint(0, 100, (4,), generator=gen)
    obs, fail = torch.randn(4, 3, generator=gen), torch.randn(4, 4, generator=gen)
    given = {"observation": obs, "failure": fail}
    assert torch.equal(recovery.predict(noisy, t, given), net.predict(noisy, t, {"observation": None, "failure": fail}))
    assert torch.equal(prior.predict(noisy, t, given), net.predict(noisy, t, {}))
    td = TensorDict({keys.NOISY_ACTION: noisy, keys.TIMESTEP: t, keys.FAILURE_CONDITION: fail}, batch_size=[4])
    assert torch.equal(recovery(td)[keys.EPS], recovery.predict(noisy, t, given))
    # shared, not copied: changing the base changes the view
    before = prior.predict(noisy, t, {})
    with torch.no_grad():
        net.net.out.bias.add_(1.0)
    torch.testing.assert_close(prior.predict(noisy, t, {}), before + 1.0)


def test_expert_view_errors():
    net = shared_net()
    with pytest.raises(RecipeError) as err:
        ExpertView(net, ["history"])
    assert err.value.key == "conditions"
    plain = build_expert({"type": "mlp", "conditions": ["observation"], **TINY}, action_shape=(1, 2),
                         condition_shapes={"observation": (3,)}, name="state")
    with pytest.raises(RecipeError, match="not nullable") as err:
        ExpertView(plain, [])
    assert err.value.key == "from"
    assert torch.equal(ExpertView(plain, ["observation"]).predict(torch.ones(1, 1, 2), torch.zeros(1), {"observation": torch.ones(1, 3)}),
                       plain.predict(torch.ones(1, 1, 2), torch.zeros(1), {"observation": torch.ones(1, 3)}))


def test_build_experts_resolves_views():
    specs = {
        "net": {"type": "mlp", "conditions": ["observation", "failure"], "condition_dropout": 0.2, **TINY,
                "data": [{"source": "demos"}]},
        "prior": {"from": "net", "conditions": []},
        "recovery": {"from": "net", "conditions": ["failure"]},
    }
    built = build_experts(specs, action_shape=(1, 2), condition_shapes={"observation": (3,), "failure": (2,)})
    assert list(built) == ["net", "prior", "recovery"]
    assert isinstance(built["recovery"], ExpertView) and built["recovery"].base is built["net"]
    assert built["recovery"].name == "recovery" and built["net"].name == "net"
    with pytest.raises(RecipeError) as err:
        build_experts({**specs, "prior": {"from": "nett", "conditions": []}}, action_shape=(1, 2),
                      condition_shapes={"observation": (3,), "failure": (2,)})
    assert err.value.key == "prior.from" and "nett" in str(err.value)


# --------------------------------------------------------------------------- registry and build_expert


def test_registry_and_custom_type():
    @register_expert("test_scaled_identity")
    def build(spec, action_shape, condition_shapes):
        return Expert(Recorder(), spec.get("conditions", []), condition_shapes=condition_shapes)

    assert {"mlp", "unet", "test_scaled_identity"} <= set(registered_experts())
    expert = build_expert({"type": "test_scaled_identity", "conditions": []}, action_shape=(2, 2), name="custom")
    assert expert.name == "custom" and expert.action_normalizer.dim == 2
    td = make_td(3, (2, 2))
    assert torch.equal(expert(td)[keys.EPS], td[keys.NOISY_ACTION])


@pytest.mark.parametrize(
    "spec, shapes, key, fragment",
    [
        ({"type": "transformer"}, {}, "type", "unknown expert type 'transformer' (known: mlp"),
        ({"conditions": []}, {}, "type", "missing 'type'"),
        ({"type": "mlp", "conditions": ["observation"]}, {}, "conditions", "'observation' is not provided"),
        ({"type": "mlp", "conditions": "observation"}, {"observation": (2,)}, "conditions", "list of names"),
        ({"type": "mlp", "hidden": [16, -1]}, {}, "hidden[1]", "positive integers"),
        ({"type": "mlp", "hidden": []}, {}, "hidden", "non-empty"),
        ({"type": "mlp", "conditioning": "attention"}, {}, "conditioning", "unknown conditioning 'attention'"),
        ({"type": "mlp", "hiden": [16]}, {}, "hiden", "unknown key 'hiden'"),
        ({"type": "mlp", "condition_dropout": 1.5}, {}, "condition_dropout", "[0, 1)"),
        ({"type": "unet", "kernel_size": 4}, {}, "kernel_size", "odd"),
        ({"type": "unet", "down_dims": [12, 32]}, {}, "n_groups", "does not divide"),
    ],
)
def test_build_expert_errors_name_the_key(spec, shapes, key, fragment):
    with pytest.raises(RecipeError) as err:
        build_expert(spec, action_shape=(2, 2), condition_shapes=shapes)
    assert err.value.key == key
    assert fragment in str(err.value)
    assert str(err.value.located(prefix="experts.state")).startswith(f"experts.state.{key}: ")


def test_non_architecture_keys_are_ignored():
    spec = {"type": "mlp", "conditions": [], **TINY, "data": {"source": "recovery"}, "train": {"epochs": 3}}
    a = build_expert(spec, action_shape=(1, 2))
    torch.manual_seed(0)
    b = build_expert({"type": "mlp", "conditions": [], **TINY}, action_shape=(1, 2))
    assert [p.shape for p in a.parameters()] == [p.shape for p in b.parameters()]


def test_state_dict_carries_normalizers_and_round_trips():
    spec = {"type": "mlp", "conditions": ["observation"], **TINY}
    a = build_expert(spec, action_shape=(2, 2), condition_shapes={"observation": (3,)})
    a.normalizers["observation"].fit(torch.randn(50, 3) * 5)
    a.action_normalizer.fit(torch.randn(50, 2, 2))
    state = a.state_dict()
    assert any(k.endswith("normalizers.observation.low") for k in state)
    assert any(k.endswith("action_normalizer.high") for k in state)
    b = build_expert(spec, action_shape=(2, 2), condition_shapes={"observation": (3,)})
    b.load_state_dict(state)
    td = make_td(4, (2, 2), observation=torch.randn(4, 3))
    assert torch.equal(a(td.clone())[keys.EPS], b(td.clone())[keys.EPS])


# --------------------------------------------------------------------------- built-in nets


@pytest.mark.parametrize(
    "spec, length",
    [
        ({"type": "mlp", **TINY}, 1),
        ({"type": "mlp", **TINY}, 8),
        ({"type": "mlp", **TINY, "conditioning": "film"}, 1),
        ({"type": "mlp", **TINY, "conditioning": "film", "activation": "silu"}, 8),
        ({"type": "unet", "down_dims": [8, 16], "time_embed": 8}, 8),
        ({"type": "unet", "down_dims": [8, 16, 16], "time_embed": 8, "kernel_size": 3}, 5),
        ({"type": "unet", "down_dims": [8, 16], "time_embed": 8}, 1),
        ({"type": "unet", "down_dims": [8, 16], "time_embed": 8, "activation": "silu"}, 8),
    ],
    ids=["mlp-L1", "mlp-L8", "film-L1", "film-L8", "unet-L8", "unet3-L5", "unet-L1", "unet-silu-L8"],
)
def test_builtin_shapes_and_gradients(spec, length):
    shapes = {"observation": (3,), "history": (2, 2)}
    expert = build_expert({**spec, "conditions": ["observation", "history"]}, action_shape=(length, 2),
                          condition_shapes=shapes)
    gen = torch.Generator().manual_seed(0)
    noisy = torch.randn(4, length, 2, generator=gen, requires_grad=True)
    obs = torch.randn(4, 3, generator=gen, requires_grad=True)
    t = torch.randint(0, 100, (4,), generator=gen)
    eps = expert.predict(noisy, t, {"observation": obs, "history": torch.randn(4, 2, 2, generator=gen)})
    assert eps.shape == (4, length, 2)
    eps.square().sum().backward()
    assert noisy.grad.abs().sum() > 0 and obs.grad.abs().sum() > 0  # both the action and the condition matter
    for name, p in expert.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert sum(p.grad.abs().sum() for p in expert.parameters()) > 0


def test_unet_output_per_sample_independent_of_batch():
    expert = build_expert({"type": "unet", "down_dims": [8, 16], "time_embed": 8}, action_shape=(8, 2))
    noisy, t = torch.randn(3, 8, 2), torch.tensor([0, 50, 99])
    together = expert.predict(noisy, t)
    alone = torch.cat([expert.predict(noisy[i : i + 1], t[i : i + 1]) for i in range(3)])
    torch.testing.assert_close(together, alone, atol=1e-5, rtol=1e-5)


def test_mlp_zero_init_outputs_zero():
    expert = build_expert({"type": "mlp", **TINY, "zero_init": True}, action_shape=(2, 2))
    assert torch.equal(expert.predict(torch.randn(3, 2, 2), torch.zeros(3)), torch.zeros(3, 2, 2))


def test_residual_expert_is_its_frozen_base_plus_a_trained_correction(tmp_path):
    """``residual: prior``: ε_recovery = ε_prior + Δ; with zero_init Δ = 0 at first; the base is not saved
    with it and receives no gradient."""
    from pathlib import Path

    from ccdp.config.load import load_recipe
    from ccdp.runs.loading import build_networks

    recipe = load_recipe(Path(__file__).resolve().parents[1] / "recipes" / "button_pressing" / "ccdp_summed.yaml")
    assert recipe.experts["recovery"]["residual"] == "prior"
    experts = build_networks(recipe)
    prior, recovery = experts["prior"], experts["recovery"]
    noisy, t = torch.randn(6, 1, 2), torch.randint(0, 100, (6,))
    failure = torch.randn(6, 2)
    torch.testing.assert_close(recovery.predict(noisy, t, {"failure": failure}), prior.predict(noisy, t, {}))
    own = {k: v for k, v in recipe.experts["recovery"].items() if k != "residual"}
    twin = build_expert(own, action_shape=(1, 2), condition_shapes={"failure": (2,)})
    assert set(recovery.state_dict()) == set(twin.state_dict())  # the base's weights are not saved with it
    with torch.no_grad():
        recovery.net.out.bias.fill_(0.5)
    out = recovery.predict(noisy, t, {"failure": failure})
    torch.testing.assert_close(out - prior.predict(noisy, t, {}), torch.full_like(out, 0.5))
    out.sum().backward()
    assert recovery.net.out.bias.grad is not None
    assert all(p.grad is None for p in prior.parameters())


def test_offset_from_feeds_the_offset_between_noisy_chunk_and_failure():
    spec = {"type": "mlp", "conditions": ["failure"], "hidden": [16], "offset_from": "failure"}
    expert = build_expert(spec, action_shape=(2, 2), condition_shapes={"failure": (4,)})
    assert expert.net.offset_from == 0
    # the context holds the time embedding (64), the failure (4) and the offset (4)
    assert expert.net.layers[0].in_features == 4 + 64 + 4 + 4
    noisy, t, z = torch.randn(3, 2, 2), torch.tensor([1, 5, 9]), torch.randn(3, 4)
    assert expert.predict(noisy, t, {"failure": z}).shape == (3, 2, 2)
    with pytest.raises(RecipeError, match="L·D = 4") as err:
        build_expert(spec, action_shape=(2, 2), condition_shapes={"failure": (3,)})
    assert err.value.key == "offset_from"


@pytest.mark.parametrize("spec, slots", [
    ({"type": "mlp", "hidden": [16, 16]}, None),
    ({"type": "unet", "down_dims": [8, 16], "time_embed": 8}, None),
    ({"type": "set_mlp", "hidden": [16, 16], "set_hidden": 8}, 4),
], ids=["mlp", "unet", "set_mlp"])
def test_activation_reaches_every_layer_and_the_time_embedding(spec, slots):
    """``activation: silu`` leaves no Mish anywhere in the network, its time embedding included; the default is
    Mish throughout (checkpoints trained before the option keep their function)."""
    shapes = {"observation": (3,)}
    conditions = ["observation"]
    if slots:
        shapes = {"failure_set": (slots * 2,), "failure_set_mask": (slots,)}
        conditions = ["failure_set"]
    kinds = {}
    for activation in ("mish", "silu"):
        extra = {} if activation == "mish" else {"activation": activation}
        net = build_expert({**spec, **extra, "conditions": conditions}, action_shape=(8, 2),
                           condition_shapes=shapes).core.net
        kinds[activation] = {type(m) for m in net.modules()} & {torch.nn.Mish, torch.nn.SiLU}
        assert {type(m) for m in net.time_embedding.modules()} & {torch.nn.Mish, torch.nn.SiLU} == kinds[activation]
    assert kinds == {"mish": {torch.nn.Mish}, "silu": {torch.nn.SiLU}}
