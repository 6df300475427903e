"""The per-step fast path and fused expert evaluation change no result.

* the sampling memos (time embedding per (batch, k), normalized conditions per tensor) give the
  very bits of a computation without them, and follow in-place writes, refits and parameter updates;
* a lone expert is called directly and still writes ε and Σγ‖ε‖²;
* views of one network are evaluated in one stacked call, equal to one call per view up to float
  rounding of the matrix products;
* ``ccdp.tdio`` reads and writes like ``td.get`` / ``td.set``, with the same shape check.
"""

import copy

import pytest
import torch
from tensordict import TensorDict

from ccdp import keys, tdio
from ccdp.composers import compose
from ccdp.diffusion import DDIMSampler, DDPMSampler, NoiseSchedule
from ccdp.experts import ExpertView, build_expert

ACTION_SHAPE = (2, 2)
SHAPES = {"observation": (3,), "failure": (4,)}


def mlp(conditions, **extra):
    torch.manual_seed(0)
    return build_expert({"type": "mlp", "conditions": conditions, "hidden": [32, 32], **extra},
                        action_shape=ACTION_SHAPE, condition_shapes=SHAPES, name="e").eval()


def shared_views():
    net = mlp(["observation", "failure"], condition_dropout=0.2)
    return net, {"prior": ExpertView(net, [], name="prior"), "state": ExpertView(net, ["observation"], name="state"),
                 "recovery": ExpertView(net, ["failure"], name="recovery")}


GRAPH = {"base": "prior", "terms": [{"expert": "state", "weight": 1.0},
                                    {"expert": "recovery", "foreach": "failures", "weight": 1.0}]}


def composed_td(batch, failures, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({keys.NOISY_ACTION: torch.randn(batch, *ACTION_SHAPE, generator=g),
                       keys.TIMESTEP: torch.randint(0, 50, (batch,), generator=g),
                       keys.OBSERVATION: torch.randn(batch, 3, generator=g),
                       keys.FAILURES: {"features": torch.randn(batch, failures, 4, generator=g),
                                       "mask": torch.rand(batch, failures, generator=g) < 0.7}}, batch_size=[batch])


@pytest.mark.parametrize("batch", [1, 5])
def test_time_embedding_lookup_is_the_computation_and_follows_parameter_updates(batch):
    embedding = mlp([]).net.time_embedding
    t = torch.tensor([7]).expand(batch)  # a sampler's stride-0 row of one timestep
    with torch.no_grad():
        first = embedding(t)
        assert torch.equal(first, embedding.compute(t.contiguous()))
        assert torch.equal(embedding(t), first)  # looked up
        embedding.mlp[0].weight.add_(0.5)  # an optimizer step, in place
        assert torch.equal(embedding(t), embedding.compute(t.contiguous()))
        assert not torch.equal(embedding(t), first)
        assert len(copy.deepcopy(embedding).memo.entries) == 0  # a copy starts empty
    assert torch.equal(embedding(t), embedding.compute(t.contiguous()))  # with autograd on: computed


def test_condition_memo_follows_in_place_writes_and_normalizer_refits():
    expert = mlp(["observation"])
    x, t = torch.randn(4, *ACTION_SHAPE), torch.full((4,), 3)
    obs = torch.randn(4, 3)

    def fresh():  # autograd on: no memo
        with torch.enable_grad():
            return expert.predict(x, t, {"observation": obs}).detach()

    with torch.no_grad():
        assert torch.equal(expert.predict(x, t, {"observation": obs}), fresh())
        obs.mul_(2.0)  # the same tensor, written in place
        assert torch.equal(expert.predict(x, t, {"observation": obs}), fresh())
        expert.normalizers["observation"].fit(torch.randn(50, 3) * 5)  # a refit
        assert torch.equal(expert.predict(x, t, {"observation": obs}), fresh())


@pytest.mark.parametrize("sampler_class", [DDPMSampler, DDIMSampler])
def test_sampling_with_the_memos_equals_the_plain_step_loop(sampler_class):
    """sample() (tabled, memos on) gives the bits of a hand loop of sampler.step over fresh predicts."""
    expert = mlp(["observation"])
    eps = compose("policy", {"policy": expert})
    sampler = sampler_class(NoiseSchedule.cosine(30)) if sampler_class is DDPMSampler else \
        sampler_class(NoiseSchedule.cosine(30), steps=6, eta=0.5)
    obs = torch.randn(3, 3)
    first = sampler.sample(eps, TensorDict({keys.OBSERVATION: obs}, [3]), ACTION_SHAPE, torch.Generator().manual_seed(4))
    again = sampler.sample(eps, TensorDict({keys.OBSERVATION: obs}, [3]), ACTION_SHAPE, torch.Generator().manual_seed(4))
    assert torch.equal(first, again)
    g = torch.Generator().manual_seed(4)
    x = torch.randn(3, *ACTION_SHAPE, generator=g)
    steps = sampler.timesteps().tolist()
    for k, t in enumerate(steps):
        t_prev = steps[k + 1] if k + 1 < len(steps) else -1
        with torch.enable_grad():
            e = expert.predict(x, torch.full((3,), t), {"observation": obs}).detach()
        x = sampler.step(e, torch.full((3,), t), torch.full((3,), t_prev), x,
                         noise=torch.randn(x.shape, generator=g)).prev_sample
    assert torch.equal(first, x)


def test_lone_expert_writes_eps_and_its_squared_norm():
    expert = mlp(["observation"])
    td = composed_td(4, 0)
    out = compose("policy", {"policy": expert})(td.clone())
    with torch.no_grad():
        reference = expert.predict(td[keys.NOISY_ACTION], td[keys.TIMESTEP], {"observation": td[keys.OBSERVATION]})
    assert torch.equal(out[keys.EPS], reference)
    assert torch.equal(out[keys.EPS_MIX_SQNORM], reference.square().flatten(1).sum(1))


@pytest.mark.parametrize("batch,failures", [(1, 0), (1, 5), (4, 3), (30, 6)])
def test_views_of_one_network_run_in_one_stacked_call_equal_to_separate_calls(batch, failures):
    net, views = shared_views()
    calls = []
    net.net.register_forward_hook(lambda module, args, out: calls.append(args[0].shape[0]))
    fused, plain = compose(GRAPH, views), compose(GRAPH, views, fuse=False)
    td = composed_td(batch, failures, seed=batch + failures)
    with torch.no_grad():
        a = fused(td.clone())
        fused_calls, calls[:] = list(calls), []
        b = plain(td.clone())
    members = int(td[keys.FAILURE_MASK].sum())
    assert fused_calls == [2 * batch + members]  # prior, state and every valid member: one call
    assert len(calls) == 2 + (members > 0)
    torch.testing.assert_close(a[keys.EPS], b[keys.EPS], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(a[keys.EPS_MIX_SQNORM], b[keys.EPS_MIX_SQNORM], rtol=1e-5, atol=1e-6)


def test_fused_sampling_matches_unfused_within_rounding():
    _, views = shared_views()
    sampler = DDPMSampler(NoiseSchedule.cosine(20))
    td = composed_td(6, 3)
    out = {fuse: sampler.sample(compose(GRAPH, views, fuse=fuse), td.exclude(keys.NOISY_ACTION, keys.TIMESTEP),
                                ACTION_SHAPE, torch.Generator().manual_seed(0)) for fuse in (True, False)}
    torch.testing.assert_close(out[True], out[False], rtol=1e-4, atol=1e-5)


def test_tdio_reads_and_writes_like_get_and_set():
    td = TensorDict({"a": torch.zeros(2, 3), "f": {"x": torch.ones(2, 1)}}, batch_size=[2])
    assert tdio.get(td, "a") is td.get("a")
    assert tdio.get(td, ("f", "x")) is td.get(("f", "x"))
    assert tdio.get(td, "missing") is None and tdio.get(td, ("f", "missing")) is None
    tdio.put(td, "b", torch.ones(2, 4))
    assert torch.equal(td["b"], torch.ones(2, 4))
    with pytest.raises(RuntimeError):
        tdio.put(td, "c", torch.zeros(3, 1))  # batch size 2: refused, as td.set refuses it
    lazy = TensorDict.lazy_stack([td[0], td[1]])
    tdio.put(lazy, "d", torch.zeros(2, 1))  # not a plain TensorDict: the public API
    assert torch.equal(tdio.get(lazy, "d"), torch.zeros(2, 1))
