"""Composers: the ε-sum's properties, foreach batching, weights, formula and graph validation."""

import math

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from ccdp import keys
from ccdp.composers import ComposedEps, Composition, ExpertNode, compose, format_formula, parse_graph
from ccdp.errors import RecipeError
from ccdp.experts import Expert, ExpertView, build_expert

B, L, D, D_Z = 5, 2, 3, 4
ACTION_SHAPE = (L, D)
SHAPES = {"observation": (3,), "history": (6,), "failure": (D_Z,)}
TINY = {"hidden": [16, 16], "time_embed": 8}


@pytest.fixture(scope="module")
def experts():
    torch.manual_seed(0)

    def mlp(conditions, **extra):
        return build_expert({"type": "mlp", "conditions": conditions, **TINY, **extra}, action_shape=ACTION_SHAPE,
                            condition_shapes=SHAPES)

    return {
        "prior": mlp([]),
        "state": mlp(["observation"]),
        "history": mlp(["history"], conditioning="film"),
        "recovery": mlp(["failure"]),
        "recovery_state": mlp(["observation", "failure"]),
        "policy": mlp(["observation", "history"]),
    }


def make_td(n_failures=3, mask=None, seed=0, t=None, batch=B):
    gen = torch.Generator().manual_seed(seed)
    if mask is None:
        mask = torch.ones(batch, n_failures, dtype=torch.bool)
    return TensorDict(
        {
            keys.NOISY_ACTION: torch.randn(batch, L, D, generator=gen),
            keys.TIMESTEP: torch.randint(0, 100, (batch,), generator=gen) if t is None else t,
            keys.OBSERVATION: torch.randn(batch, 3, generator=gen),
            keys.HISTORY: torch.randn(batch, 6, generator=gen),
            keys.FAILURES: {"features": torch.randn(batch, n_failures, D_Z, generator=gen), "mask": mask},
        },
        batch_size=[batch],
    )


def eps_of(expert, td, failure=None):
    """An expert's ε on td by hand (the failure condition given explicitly)."""
    conditions = {"observation": td[keys.OBSERVATION], "history": td[keys.HISTORY], "failure": failure}
    return expert.predict(td[keys.NOISY_ACTION], td[keys.TIMESTEP], conditions)


class CallCounter:
    """Counts forward calls of a module and records each call's batch size."""

    def __init__(self, module: nn.Module):
        self.batches = []
        self.handle = module.register_forward_hook(lambda mod, args, out: self.batches.append(args[0].shape[0]))

    @property
    def calls(self):
        return len(self.batches)

    def close(self):
        self.handle.remove()


@pytest.fixture
def count():
    counters = []

    def attach(expert):
        counter = CallCounter(expert.net)
        counters.append(counter)
        return counter

    yield attach
    for counter in counters:
        counter.close()


PAPER_GRAPH = {
    "base": "prior",
    "terms": [
        {"expert": "state", "weight": 1.0},
        {"expert": "history", "weight": 0.5},
        {"expert": "recovery", "foreach": "failures", "weight": 2.0},
    ],
}


def with_weights(w_state, w_history, w_recovery, **recovery):
    graph = {"base": "prior", "terms": [dict(t) for t in PAPER_GRAPH["terms"]]}
    for term, w in zip(graph["terms"], (w_state, w_history, w_recovery)):
        term["weight"] = w
    graph["terms"][2].update(recovery)
    return graph


# --------------------------------------------------------------------------- properties of the sum


def test_all_weights_zero_is_exactly_the_base(experts):
    td = make_td()
    composed = compose(with_weights(0.0, 0.0, 0.0), experts)
    assert isinstance(composed, ComposedEps)
    assert torch.equal(composed(td)[keys.EPS], eps_of(experts["prior"], td))


def test_one_expert_graph_is_exactly_that_expert(experts):
    td = make_td()
    composed = compose("policy", experts)
    assert composed.in_keys == [keys.NOISY_ACTION, keys.TIMESTEP, keys.OBSERVATION, keys.HISTORY]
    assert torch.equal(composed(td.clone())[keys.EPS], experts["policy"](td.clone())[keys.EPS])
    assert torch.equal(compose({"expert": "policy"}, experts).eps_from(td), eps_of(experts["policy"], td))


def test_weights_are_linear(experts):
    td = make_td()
    base = eps_of(experts["prior"], td)
    for index in range(3):
        one = [0.0, 0.0, 0.0]
        one[index] = 1.0
        two = [0.0, 0.0, 0.0]
        two[index] = 2.0
        c1 = compose(with_weights(*one), experts).eps_from(td) - base
        c2 = compose(with_weights(*two), experts).eps_from(td) - base
        assert c1.abs().max() > 1e-3
        torch.testing.assert_close(c2, 2 * c1, atol=1e-6, rtol=0)


def test_paper_graph_equals_hand_computation(experts):
    td = make_td(n_failures=3)
    base = eps_of(experts["prior"], td)
    expected = (
        base
        + 1.0 * (eps_of(experts["state"], td) - base)
        + 0.5 * (eps_of(experts["history"], td) - base)
        + sum(2.0 * (eps_of(experts["recovery"], td, td[keys.FAILURE_FEATURES][:, i]) - base) for i in range(3))
    )
    torch.testing.assert_close(compose(PAPER_GRAPH, experts).eps_from(td), expected, atol=1e-6, rtol=0)


# --------------------------------------------------------------------------- foreach


def test_foreach_equals_sum_of_single_terms_and_is_one_call(experts, count):
    n = 4
    td = make_td(n_failures=n)
    features = td[keys.FAILURE_FEATURES]
    composed = compose({"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "weight": 1.5}]},
                       experts)
    recovery = count(experts["recovery"])
    prior = count(experts["prior"])
    out = composed(td)[keys.EPS]
    assert recovery.batches == [B * n]  # ONE call over all B × N members
    assert prior.calls == 1
    base = eps_of(experts["prior"], td)
    singles = sum(1.5 * (eps_of(experts["recovery"], td, features[:, i]) - base) for i in range(n))
    torch.testing.assert_close(out, base + singles, atol=1e-6, rtol=0)
    # the same as N one-failure graphs whose plain term reads that failure from the tensordict
    single_term = compose({"base": "prior", "terms": [{"expert": "recovery", "weight": 1.5}]}, experts)
    assert keys.FAILURE_CONDITION in single_term.in_keys
    contributions = []
    for i in range(n):
        one = td.exclude(keys.FAILURES)
        one[keys.FAILURE_CONDITION] = features[:, i]
        contributions.append(single_term.eps_from(one) - base)
    torch.testing.assert_close(out - base, sum(contributions), atol=1e-6, rtol=0)


def test_foreach_mean_divides_by_valid_members(experts):
    mask = torch.tensor([[1, 1, 1, 0], [1, 0, 0, 0], [0, 0, 0, 0], [1, 1, 1, 1], [0, 1, 0, 1]], dtype=torch.bool)
    td = make_td(n_failures=4, mask=mask)
    base = eps_of(experts["prior"], td)
    summed = compose(with_weights(0.0, 0.0, 2.0), experts).eps_from(td) - base
    mean = compose(with_weights(0.0, 0.0, 2.0, reduce="mean"), experts).eps_from(td) - base
    n_valid = mask.sum(1)
    torch.testing.assert_close(mean, summed / n_valid.clamp(min=1)[:, None, None], atol=1e-6, rtol=0)
    assert torch.equal(mean[2], torch.zeros(L, D))  # no valid member: contributes 0
    # by hand for element 4 (members 1 and 3 valid)
    feats = td[keys.FAILURE_FEATURES]
    by_hand = sum(eps_of(experts["recovery"], td, feats[:, i])[4] - base[4] for i in (1, 3)) * 2.0 / 2
    torch.testing.assert_close(mean[4], by_hand, atol=1e-6, rtol=0)


def test_masked_members_contribute_nothing(experts, count):
    mask = torch.tensor([[1, 0, 1], [0, 0, 0], [1, 1, 1], [0, 1, 0], [1, 0, 0]], dtype=torch.bool)
    td = make_td(n_failures=3, mask=mask)
    composed = compose(PAPER_GRAPH, experts)
    out = composed.eps_from(td)
    garbage = td.clone()
    features = garbage[keys.FAILURE_FEATURES]
    features[~mask] = float("nan")  # even NaN in a masked slot changes nothing
    recovery = count(experts["recovery"])
    assert torch.equal(composed.eps_from(garbage), out)
    assert recovery.batches == [int(mask.sum())]
    # and equals the graph with only the valid members, one element at a time
    for b in range(B):
        valid = mask[b].nonzero().squeeze(1)
        single = make_td(n_failures=len(valid))[b : b + 1]
        single.update(td[b : b + 1].exclude(keys.FAILURES))
        single[keys.FAILURE_FEATURES] = td[keys.FAILURE_FEATURES][b : b + 1, valid]
        torch.testing.assert_close(composed.eps_from(single)[0], out[b], atol=1e-6, rtol=0)


def test_no_failures_is_the_failure_free_graph(experts, count):
    free = compose({"base": "prior", "terms": PAPER_GRAPH["terms"][:2]}, experts)
    composed = compose(PAPER_GRAPH, experts)
    recovery = count(experts["recovery"])
    for td in (make_td(n_failures=0), make_td(n_failures=2, mask=torch.zeros(B, 2, dtype=torch.bool))):
        assert td[keys.FAILURE_FEATURES].shape[1] in (0, 2)
        assert torch.equal(composed.eps_from(td), free.eps_from(td))
    missing = make_td().exclude(keys.FAILURES)
    assert torch.equal(composed(missing)[keys.EPS], free.eps_from(missing))
    assert recovery.calls == 0


def test_foreach_binds_failure_beside_other_conditions(experts):
    td = make_td(n_failures=2, mask=torch.tensor([[1, 1], [1, 0], [0, 1], [1, 1], [0, 0]], dtype=torch.bool))
    composed = compose({"base": "prior", "terms": [{"expert": "recovery_state", "foreach": "failures"}]}, experts)
    assert keys.OBSERVATION in composed.in_keys and keys.FAILURE_CONDITION not in composed.in_keys
    base = eps_of(experts["prior"], td)
    expected = base.clone()
    for b in range(B):
        for i in range(2):
            if td[keys.FAILURE_MASK][b, i]:
                expected[b] += (eps_of(experts["recovery_state"], td, td[keys.FAILURE_FEATURES][:, i]) - base)[b]
    torch.testing.assert_close(composed.eps_from(td), expected, atol=1e-6, rtol=0)


def test_foreach_over_a_subgraph_reuses_outer_experts(experts, count):
    td = make_td(n_failures=3)
    graph = {"base": "prior", "terms": [
        {"node": {"base": "state", "terms": [{"expert": "recovery", "weight": 0.5}]}, "foreach": "failures",
         "reduce": "mean"}]}
    state, recovery = count(experts["state"]), count(experts["recovery"])
    out = compose(graph, experts).eps_from(td)
    assert state.batches == [B] and recovery.batches == [3 * B]
    base, s = eps_of(experts["prior"], td), eps_of(experts["state"], td)
    members = [s + 0.5 * (eps_of(experts["recovery"], td, td[keys.FAILURE_FEATURES][:, i]) - s) for i in range(3)]
    torch.testing.assert_close(out, base + sum(m - base for m in members) / 3, atol=1e-6, rtol=0)


# --------------------------------------------------------------------------- weights, ops, nesting, sharing


def test_after_failure_weight_switches_per_element(experts):
    mask = torch.tensor([[0, 0], [1, 0], [0, 0], [0, 1], [1, 1]], dtype=torch.bool)
    td = make_td(n_failures=2, mask=mask)
    graph = {"base": "prior", "terms": [{"expert": "history", "weight": {"value": 1.0, "after_failure": 0.2}}]}
    composed = compose(graph, experts)
    assert keys.FAILURE_MASK in composed.in_keys
    base = eps_of(experts["prior"], td)
    diff = eps_of(experts["history"], td) - base
    weight = torch.tensor([1.0, 0.2, 1.0, 0.2, 0.2])[:, None, None]
    torch.testing.assert_close(composed.eps_from(td), base + weight * diff, atol=1e-6, rtol=0)


def test_schedule_weight_follows_denoising_progress(experts):
    t = torch.tensor([99, 0, 33, 66, 99])  # T = 100: progress 0, 1, 2/3, 1/3, 0
    td = make_td(t=t)
    graph = {"base": "prior", "terms": [{"expert": "state", "weight": {"schedule": "linear", "start": 2.0, "end": 0.0}}]}
    composed = compose(graph, experts, num_train_steps=100)
    base = eps_of(experts["prior"], td)
    diff = eps_of(experts["state"], td) - base
    weight = torch.tensor([2.0, 0.0, 2.0 / 3, 4.0 / 3, 2.0])[:, None, None]
    torch.testing.assert_close(composed.eps_from(td), base + weight * diff, atol=1e-6, rtol=0)
    with pytest.raises(RecipeError, match="num_train_steps") as err:
        compose(graph, experts)
    assert err.value.key == "terms[0].weight"


def norm_gain_by_hand(base, guidance, ratio, floor, cap):
    gain = ratio * base.flatten(1).norm(dim=1) / guidance.flatten(1).norm(dim=1)
    return gain.clamp(min=floor, max=cap)


@pytest.mark.parametrize("ratio,floor,cap", [(0.5, 0.0, 4.0), (2.0, 1.0, 3.0), (0.01, 0.0, 1.0)])
def test_adaptive_norm_weight_equals_hand_computation(experts, ratio, floor, cap):
    td = make_td(n_failures=3)
    weight = {"adaptive": "norm", "weight": 1.5, "ratio": ratio, "floor": floor, "cap": cap}
    graph = {"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "weight": weight}]}
    base = eps_of(experts["prior"], td)
    diff = sum(eps_of(experts["recovery"], td, td[keys.FAILURE_FEATURES][:, i]) - base for i in range(3))
    w = 1.5 * norm_gain_by_hand(base, 1.5 * diff, ratio, floor, cap)
    torch.testing.assert_close(compose(graph, experts).eps_from(td), base + w[:, None, None] * diff,
                               atol=1e-5, rtol=0)
    # each element's step along the term is ratio x |eps_base| long wherever the gain is not clamped
    step = (w[:, None, None] * diff).flatten(1).norm(dim=1)
    inside = (norm_gain_by_hand(base, 1.5 * diff, ratio, 0.0, math.inf) - w / 1.5).abs() < 1e-6
    torch.testing.assert_close(step[inside], ratio * base.flatten(1).norm(dim=1)[inside], atol=1e-5, rtol=1e-5)


def test_adaptive_weight_keeps_its_inner_after_failure_switch(experts):
    mask = torch.tensor([[0, 0], [1, 0], [0, 0], [0, 1], [1, 1]], dtype=torch.bool)
    td = make_td(n_failures=2, mask=mask)
    weight = {"adaptive": "norm", "weight": {"value": 0.0, "after_failure": 1.0}, "ratio": 0.3, "cap": 5.0}
    composed = compose({"base": "prior", "terms": [{"expert": "state", "weight": weight}]}, experts)
    assert keys.FAILURE_MASK in composed.in_keys
    base = eps_of(experts["prior"], td)
    diff = eps_of(experts["state"], td) - base
    inner = torch.tensor([0.0, 1.0, 0.0, 1.0, 1.0])
    w = inner * norm_gain_by_hand(base, diff, 0.3, 0.0, 5.0)
    torch.testing.assert_close(composed.eps_from(td), base + w[:, None, None] * diff, atol=1e-5, rtol=0)
    assert "norm[w(0.0→1.0)](ratio=0.3, cap=5.0)" in composed.formula()
    # adaptive: norm beside value / after_failure is the same weight (what --set ...weight.adaptive=norm makes)
    beside = {"adaptive": "norm", "value": 0.0, "after_failure": 1.0, "ratio": 0.3, "cap": 5.0}
    composed = compose({"base": "prior", "terms": [{"expert": "state", "weight": beside}]}, experts)
    torch.testing.assert_close(composed.eps_from(td), base + w[:, None, None] * diff, atol=1e-5, rtol=0)


def test_adaptive_weight_with_nothing_to_steer_keeps_the_base(experts):
    td = make_td(n_failures=2, mask=torch.zeros(B, 2, dtype=torch.bool))
    weight = {"adaptive": "norm", "ratio": 1.0, "floor": 1.0, "cap": 8.0}
    graph = {"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "weight": weight}]}
    out = compose(graph, experts).eps_from(td)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, eps_of(experts["prior"], td), atol=0, rtol=0)


def test_a_registered_adaptive_scheme_is_composed(experts):
    from ccdp.composers import register_adaptive_weight, registered_adaptive_weights

    @register_adaptive_weight("half_where_far")
    def half_where_far(base, guidance, limit: float = 1.0):
        return torch.where(guidance.flatten(1).norm(dim=1) > limit, 0.5, 1.0)

    assert "half_where_far" in registered_adaptive_weights()
    td = make_td()
    graph = {"base": "prior", "terms": [{"expert": "state", "weight": {"adaptive": "half_where_far", "weight": 2.0,
                                                                        "limit": 3.0}}]}
    base = eps_of(experts["prior"], td)
    diff = eps_of(experts["state"], td) - base
    w = 2.0 * torch.where((2.0 * diff).flatten(1).norm(dim=1) > 3.0, 0.5, 1.0)
    torch.testing.assert_close(compose(graph, experts).eps_from(td), base + w[:, None, None] * diff, atol=1e-6, rtol=0)


@pytest.mark.parametrize("weight,key,message", [
    ({"adaptive": "superdiff"}, "terms[0].weight.adaptive", "unknown adaptive weight 'superdiff' (known: "),
    ({"adaptive": "norm", "gain": 2.0}, "terms[0].weight.gain", "takes weight, ratio, floor, cap"),
    ({"adaptive": "norm", "ratio": -1.0}, "terms[0].weight.ratio", "must be >= 0"),
    ({"adaptive": "norm", "floor": 5.0}, "terms[0].weight.floor", "above cap (4.0)"),
    ({"adaptive": "norm", "cap": "big"}, "terms[0].weight.cap", "expected a number"),
    ({"adaptive": "norm", "weight": {"adaptive": "norm"}}, "terms[0].weight.weight", "cannot itself be adaptive"),
    ({"adaptive": "norm", "weight": {"value": 1.0}}, "terms[0].weight.weight", "missing 'after_failure'"),
    ({"adaptive": "norm", "weight": 1.0, "value": 1.0}, "terms[0].weight.weight", "not both"),
])
def test_bad_adaptive_weight_names_its_key(experts, weight, key, message):
    with pytest.raises(RecipeError) as err:
        compose({"base": "prior", "terms": [{"expert": "state", "weight": weight}]}, experts)
    assert err.value.key == key
    assert message in str(err.value)


def test_not_flips_the_sign_and_warns(experts):
    td = make_td()
    base = eps_of(experts["prior"], td)
    plus = compose({"base": "prior", "terms": [{"expert": "state", "weight": 0.7}]}, experts).eps_from(td)
    with pytest.warns(UserWarning, match="experimental"):
        minus = compose({"base": "prior", "terms": [{"expert": "state", "weight": 0.7, "op": "not"}]}, experts)
    torch.testing.assert_close(minus.eps_from(td) - base, -(plus - base), atol=1e-6, rtol=0)


def test_nested_graph_equals_hand_computation(experts):
    td = make_td(n_failures=2)
    graph = {"base": "prior", "terms": [
        {"node": {"base": "state", "terms": [{"expert": "history", "weight": 0.3}]}, "weight": 0.8},
        {"expert": "recovery", "foreach": "failures", "weight": 1.0},
    ]}
    p, s, h = (eps_of(experts[n], td) for n in ("prior", "state", "history"))
    inner = s + 0.3 * (h - s)
    rec = sum(eps_of(experts["recovery"], td, td[keys.FAILURE_FEATURES][:, i]) - p for i in range(2))
    torch.testing.assert_close(compose(graph, experts).eps_from(td), p + 0.8 * (inner - p) + rec, atol=1e-6, rtol=0)


def test_shared_node_is_evaluated_once(experts, count):
    td = make_td()
    graph = {"base": "prior", "terms": [
        "state",
        {"node": {"base": "state", "terms": [{"expert": "history"}, {"expert": "prior", "weight": 0.1}]}},
        {"expert": "state", "weight": 0.5},
    ]}
    counters = {name: count(experts[name]) for name in ("prior", "state", "history")}
    compose(graph, experts)(td)
    assert {name: c.calls for name, c in counters.items()} == {"prior": 1, "state": 1, "history": 1}


def test_shared_network_views_compose(experts):
    net = build_expert({"type": "mlp", "conditions": ["observation", "failure"], "condition_dropout": 0.2, **TINY},
                       action_shape=ACTION_SHAPE, condition_shapes=SHAPES, name="net")
    views = {"prior": ExpertView(net, []), "state": ExpertView(net, ["observation"]),
             "recovery": ExpertView(net, ["failure"])}
    td = make_td(n_failures=2)
    composed = compose({"base": "prior", "terms": ["state", {"expert": "recovery", "foreach": "failures"}]}, views)
    assert {id(p) for p in composed.parameters()} == {id(p) for p in net.parameters()}
    noisy, t = td[keys.NOISY_ACTION], td[keys.TIMESTEP]
    p = net.predict(noisy, t, {})
    s = net.predict(noisy, t, {"observation": td[keys.OBSERVATION]})
    r = sum(net.predict(noisy, t, {"failure": td[keys.FAILURE_FEATURES][:, i]}) - p for i in range(2))
    torch.testing.assert_close(composed.eps_from(td), s + r, atol=1e-6, rtol=0)


class NaNWhereNegative(nn.Module):
    """ε = noisy, except NaN for the samples whose first action value is negative."""

    def forward(self, noisy, t, *conditions):
        bad = noisy[:, 0, 0] < 0
        return torch.where(bad[:, None, None], torch.full_like(noisy, float("nan")), noisy)


def test_nonfinite_term_falls_back_to_base(experts):
    wild = Expert(NaNWhereNegative(), [], name="wild")
    pool = {**experts, "wild": wild}
    td = make_td()
    bad = td[keys.NOISY_ACTION][:, 0, 0] < 0
    assert 0 < bad.sum() < B
    graph = {"base": "prior", "terms": [{"expert": "wild", "weight": 0.5}, {"expert": "state"}]}
    out = compose(graph, pool).eps_from(td)
    p, s = eps_of(experts["prior"], td), eps_of(experts["state"], td)
    expected = s + torch.where(bad[:, None, None], 0.0, 0.5 * (td[keys.NOISY_ACTION] - p))
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, expected, atol=1e-6, rtol=0)
    assert torch.isnan(compose(graph, pool, nonfinite="propagate").eps_from(td)[bad]).all()


def test_gradients_flow_through_the_composition(experts):
    td = make_td(n_failures=2)
    noisy = td[keys.NOISY_ACTION].clone().requires_grad_(True)
    td[keys.NOISY_ACTION] = noisy
    composed = compose(PAPER_GRAPH, experts)
    composed.eps_from(td).sum().backward()
    assert noisy.grad.abs().sum() > 0
    assert experts["recovery"].net.out.weight.grad.abs().sum() > 0
    for e in experts.values():
        e.zero_grad()


def test_composed_exposes_graph_and_experts(experts):
    composed = compose(PAPER_GRAPH, experts)
    assert set(composed.experts) == {"prior", "state", "history", "recovery"}
    assert composed.experts["state"] is experts["state"]
    assert isinstance(composed.graph, Composition) and composed.graph.base == ExpertNode("prior")
    assert composed.in_keys == [keys.NOISY_ACTION, keys.TIMESTEP, keys.OBSERVATION, keys.HISTORY,
                                keys.FAILURE_FEATURES, keys.FAILURE_MASK]
    assert composed.out_keys == [keys.EPS, keys.EPS_MIX_SQNORM]


def test_foreach_needs_an_expert_taking_the_failure_condition(experts):
    with pytest.raises(RecipeError, match="'failure' condition") as err:
        compose({"base": "prior", "terms": ["state", {"expert": "history", "foreach": "failures"}]}, experts)
    assert err.value.key == "terms[1].foreach"


# --------------------------------------------------------------------------- formula


NAMES = ["prior", "state", "history", "recovery"]


@pytest.mark.parametrize(
    "graph, formula",
    [
        ({"base": "prior", "terms": [{"expert": "state", "weight": 1.0},
                                     {"expert": "recovery", "foreach": "failures", "weight": 2.0}]},
         "ε = prior + 1.0·(state − prior) + Σ_failures 2.0·(recovery − prior)"),
        ("state", "ε = state"),
        ({"base": "prior", "terms": [{"expert": "state", "op": "not", "weight": 0.5}]}, "ε = prior − 0.5·(state − prior)"),
        ({"base": "prior", "terms": [{"expert": "history", "weight": {"value": 1.0, "after_failure": 0.2}}]},
         "ε = prior + w(1.0→0.2)·(history − prior)"),
        ({"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "reduce": "mean"}]},
         "ε = prior + mean_failures 1.0·(recovery − prior)"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": {"schedule": "linear", "start": 1, "end": 0}}]},
         "ε = prior + linear(start=1.0, end=0.0)·(state − prior)"),
        ({"base": "prior", "terms": [{"node": {"base": "state", "terms": ["history"]}, "weight": 0.5}]},
         "ε = prior + 0.5·((state + 1.0·(history − state)) − prior)"),
    ],
)
def test_formula(graph, formula):
    node = parse_graph(graph, NAMES)
    assert node.formula() == formula == format_formula(node)


# --------------------------------------------------------------------------- parse_graph errors


def _cycle():
    graph = {"base": "prior", "terms": []}
    graph["terms"].append({"node": graph})
    return graph


NESTED = {"base": "prior", "terms": [{"node": {"base": "state", "terms": ["history", "recovery", {"expert": "nope"}]}}]}


@pytest.mark.parametrize(
    "graph, key, fragment",
    [
        ({"base": "prior", "terms": ["state", {"expert": "statte"}]}, "terms[1].expert",
         "unknown expert 'statte' (known: prior, state, history, recovery)"),
        ({"base": "prior", "terms": ["state", "statte"]}, "terms[1]", "unknown expert 'statte'"),
        ("polcy", None, "unknown expert 'polcy'"),
        ({"base": "priorr", "terms": []}, "base", "unknown expert 'priorr'"),
        (NESTED, "terms[0].node.terms[2].expert", "unknown expert 'nope'"),
        ({"base": "prior", "terms": ["state", {"expert": "state", "op": "or"}]}, "terms[1].op", "unknown op 'or'"),
        ({"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "reduce": "max"}]},
         "terms[0].reduce", "unknown reduce 'max'"),
        ({"base": "prior", "terms": [{"expert": "state", "reduce": "mean"}]}, "terms[0].reduce", "needs a foreach"),
        ({"base": "prior", "terms": [{"expert": "recovery", "foreach": "successes"}]}, "terms[0].foreach",
         "foreach over unknown set 'successes' (known: failures)"),
        ({"base": "prior", "terms": [{"node": {"base": "prior", "terms": [
            {"expert": "recovery", "foreach": "failures"}]}, "foreach": "failures"}]},
         "terms[0].node.terms[0].foreach", "inside a foreach over the same set"),
        ({"base": "prior", "terms": ["state", {"expert": "state", "weight": True}]}, "terms[1].weight", "got True"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": "2"}]}, "terms[0].weight", "must be a number"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": float("nan")}]}, "terms[0].weight", "finite"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": float("inf")}]}, "terms[0].weight", "finite"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": {"value": 1.0, "after_failure": "low"}}]},
         "terms[0].weight.after_failure", "expected a number"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": {"value": 1.0}}]}, "terms[0].weight",
         "missing 'after_failure'"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": {"value": 1.0, "after_failure": 0.1, "x": 1}}]},
         "terms[0].weight.x", "unknown key 'x'"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": {"schedule": "sawtooth"}}]},
         "terms[0].weight.schedule", "unknown weight schedule 'sawtooth' (known: constant, cosine, linear)"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": {"schedule": "linear", "stop": 0.0}}]},
         "terms[0].weight.stop", "takes start, end"),
        ({"base": "prior", "terms": [{"expert": "state", "weight": {"schedule": "linear", "end": math.inf}}]},
         "terms[0].weight.end", "finite"),
        ({"base": "prior", "terms": [{"expert": "state", "wieght": 2.0}]}, "terms[0].wieght", "unknown key 'wieght'"),
        ({"base": "prior", "terms": [], "colour": "red"}, "colour", "unknown key 'colour'"),
        ({"expert": "state", "weight": 1.0}, "weight", "unknown key 'weight' in an expert node"),
        ({"terms": ["state"]}, "base", "needs a 'base'"),
        ({"base": "", "terms": ["state"]}, "base", "needs a 'base'"),
        ({"base": "prior"}, "terms", "needs a 'terms' list"),
        ({"base": "prior", "terms": "state"}, "terms", "must be a list"),
        ({"base": "prior", "terms": [{"weight": 2.0}]}, "terms[0]", "exactly one of 'expert"),
        ({"base": "prior", "terms": [{"expert": "state", "node": "history"}]}, "terms[0]", "got both"),
        ({"base": "prior", "terms": [{"base": "state", "terms": []}]}, "terms[0]", "wrap a composition as 'node:"),
        ({"base": "prior", "terms": [3]}, "terms[0]", "must be an expert name or a mapping"),
        (_cycle(), "terms[0].node", "cycle"),
    ],
)
def test_parse_graph_errors_name_the_key(graph, key, fragment):
    with pytest.raises(RecipeError) as err:
        parse_graph(graph, NAMES)
    assert err.value.key == key
    assert fragment in str(err.value)
    located = str(err.value.located(source="ccdp.yaml", prefix="graph"))
    assert located.startswith(f"ccdp.yaml: graph{'.' + key if key else ''}: ")


# --------------------------------------------------------------------------- the design's example, verbatim


def test_design_compose_in_python_example():
    import torch
    from tensordict import TensorDict
    from ccdp.experts import build_expert
    from ccdp.composers import compose
    from ccdp.diffusion import NoiseSchedule, DDIMSampler

    action_shape = (1, 2)                                     # (L, action dim)
    experts = {
        "prior":    build_expert({"type": "mlp", "conditions": [], "hidden": [64, 64]},
                                 action_shape=action_shape, condition_shapes={}),
        "recovery": build_expert({"type": "mlp", "conditions": ["failure"], "hidden": [64, 64]},
                                 action_shape=action_shape, condition_shapes={"failure": (2,)}),
    }
    eps = compose({"base": "prior",
                   "terms": [{"expert": "recovery", "foreach": "failures", "weight": 2.0}]}, experts)
    td = TensorDict({"failures": {"features": torch.randn(4, 3, 2),
                                  "mask": torch.ones(4, 3, dtype=torch.bool)}}, batch_size=[4])
    sampler = DDIMSampler(NoiseSchedule.cosine(100), steps=10)
    actions = sampler.sample(eps, td, action_shape, generator=torch.Generator().manual_seed(0))
    assert actions.shape == (4, 1, 2)


def test_composed_module_reports_the_weighted_sum_of_squared_eps():
    """Σ_i γ_i ‖ε_i‖² beside ε̂, with γ_base = 1 − Σ others, foreach members and masks included (SMC's input)."""
    from ccdp.experts import build_expert

    torch.manual_seed(0)
    shape = (2, 3)
    experts = {
        "prior": build_expert({"type": "mlp", "conditions": [], "hidden": [16]}, action_shape=shape,
                              condition_shapes={}),
        "state": build_expert({"type": "mlp", "conditions": ["observation"], "hidden": [16]}, action_shape=shape,
                              condition_shapes={"observation": (4,)}),
        "recovery": build_expert({"type": "mlp", "conditions": ["failure"], "hidden": [16]}, action_shape=shape,
                                 condition_shapes={"failure": (6,)}),
    }
    eps = compose({"base": "prior", "terms": [{"expert": "state", "weight": 0.7},
                                              {"expert": "recovery", "foreach": "failures", "weight": 1.5}]}, experts)
    B, N = 3, 2
    td = TensorDict({keys.NOISY_ACTION: torch.randn(B, *shape), keys.TIMESTEP: torch.tensor([5, 50, 90]),
                     keys.OBSERVATION: torch.randn(B, 4),
                     "failures": {"features": torch.randn(B, N, 6),
                                  "mask": torch.tensor([[True, True], [True, False], [False, False]])}},
                    batch_size=[B])
    out = eps(td.clone())
    sq = lambda e: e.square().flatten(1).sum(1)  # noqa: E731
    t, a = td[keys.TIMESTEP], td[keys.NOISY_ACTION]
    e_prior = experts["prior"].predict(a, t, {})
    e_state = experts["state"].predict(a, t, {"observation": td[keys.OBSERVATION]})
    for b in range(B):
        members = td["failures", "features"][b][td["failures", "mask"][b]]
        n = members.shape[0]
        e_rec = [experts["recovery"].predict(a[b:b + 1], t[b:b + 1], {"failure": z[None]}) for z in members]
        gamma_prior = 1 - 0.7 - 1.5 * n
        expected_eps = gamma_prior * e_prior[b] + 0.7 * e_state[b] + sum(1.5 * e[0] for e in e_rec)
        expected_q = gamma_prior * sq(e_prior)[b] + 0.7 * sq(e_state)[b] + sum(1.5 * sq(e)[0] for e in e_rec)
        assert torch.allclose(out[keys.EPS][b], expected_eps, atol=1e-5)
        assert torch.allclose(out[keys.EPS_MIX_SQNORM][b], expected_q, atol=1e-4)


# --------------------------------------------------------------------------- exact-score experts


def test_mixture_experts_compose_to_the_oracle_sum():
    from ccdp.diffusion import NoiseSchedule
    from ccdp.diffusion.exact import ComposedMixtureEps, MixtureExpert

    schedule = NoiseSchedule.cosine(100)
    means = torch.tensor([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]], dtype=torch.float64)
    uniform = torch.full((4,), 0.25, dtype=torch.float64)
    prior = MixtureExpert(schedule, means, 0.1, weights=uniform, name="prior")
    recovery = MixtureExpert(schedule, means, 0.1, failure_keep=0.025, name="recovery")
    gen = torch.Generator().manual_seed(0)
    td = TensorDict({keys.NOISY_ACTION: torch.randn(6, 1, 2, generator=gen),
                     keys.TIMESTEP: torch.randint(0, 100, (6,), generator=gen),
                     keys.FAILURES: {"features": means[:2].float().expand(6, -1, -1).clone(),
                                     "mask": torch.ones(6, 2, dtype=torch.bool)}}, batch_size=[6])
    graph = {"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "weight": 0.7}]}
    composed = compose(graph, {"prior": prior, "recovery": recovery}).eps_from(td)
    rec = [torch.tensor([0.025 if m == i else 0.325 for m in range(4)], dtype=torch.float64) for i in range(2)]
    oracle = ComposedMixtureEps([(1 - 2 * 0.7, uniform)] + [(0.7, r) for r in rec], schedule, means, 0.1)
    torch.testing.assert_close(composed, oracle(td.clone())[keys.EPS], atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="not both"):
        MixtureExpert(schedule, means, 0.1, weights=uniform, failure_keep=0.1)


def test_adaptive_norm_weight_lands_nearer_the_exact_product_than_the_fixed_one():
    """benchmarks/studies/adaptive_weights.py's setting, 1 000 samples: the recipe's fixed weight 1 leaves the
    remaining mode under-sampled (total variation about 0.17 from the exact product's mode shares); the norm
    weight at ratio 1, cap 8 lands within about 0.03 of it, at the same ε calls."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "studies" / "adaptive_weights.py"
    spec = importlib.util.spec_from_file_location("adaptive_weights", path)
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    tv = {name: study.distance(weight, {"type": "ddpm"}, scenes=1000)[1]
          for name, weight in (("fixed", 1.0), ("norm", {"adaptive": "norm", "ratio": 1.0, "cap": 8.0}))}
    assert tv["fixed"] > 0.12 and tv["norm"] < 0.06, tv
