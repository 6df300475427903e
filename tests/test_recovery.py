"""Recovery data (paper §IV-C, eq. 6): the pairing rule, synthesis on tiny trained experts, and that a policy
with no recorded failure samples exactly as the failure-free graph."""

import json

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from ccdp import keys
from ccdp.composers import compose
from ccdp.demos.dataset import record_demos
from ccdp.diffusion import DDIMSampler, build_schedule
from ccdp.errors import RecipeError
from ccdp.experts import build_expert
from ccdp.policy.memory import FailureMemory
from ccdp.policy.policy import CCDPPolicy
from ccdp.config.load import load_recipe
from ccdp.train.recovery import pair_mask, synthesize
from ccdp.tasks import make_env, task_info
from ccdp.train.log import LossLog
from ccdp.runs.normalizers import Normalizers
from ccdp.train.fit import fit_expert
from ccdp.train.data import merge_rows

SHAPES = {"observation": (2,), "failure": (2,)}
ACTION_SHAPE = (1, 2)
GRAPH_WITH_FAILURES = {"base": "prior", "terms": [{"expert": "state", "weight": 1.0},
                                                  {"expert": "recovery", "foreach": "failures", "weight": 1.0}]}
GRAPH_WITHOUT = {"base": "prior", "terms": [{"expert": "state", "weight": 1.0}]}


# ----------------------------------------------------------------- pair_mask
def _group(z, x):
    """One group (S = 1) of A samples with 1-D key features z and states x."""
    return (torch.tensor(z, dtype=torch.float32).reshape(1, -1, 1),
            torch.tensor(x, dtype=torch.float32).reshape(1, -1, 1))


def test_delta_z_threshold_is_strict():
    z, x = _group([0.0, 0.5], [0.0, 0.0])  # ‖Δz‖² = 0.25 exactly (representable)
    assert not pair_mask(z, x, delta_z=0.25, delta_x=1.0).any()  # exactly at δ_z: excluded
    assert pair_mask(z, x, delta_z=0.2499, delta_x=1.0)[0].tolist() == [[False, True], [True, False]]


def test_delta_x_threshold_is_strict():
    z, x = _group([0.0, 1.0], [0.0, 0.25])  # ‖Δx‖² = 0.0625 exactly
    assert not pair_mask(z, x, delta_z=0.5, delta_x=0.0625).any()  # exactly at δ_x: excluded
    assert pair_mask(z, x, delta_z=0.5, delta_x=0.0626).sum() == 2


def test_far_in_z_but_far_in_x_is_dropped():
    # a0, a1 far apart in z at close states; a2 far in z from both but at a distant state
    z, x = _group([0.0, 1.0, -1.0], [0.0, 0.01, 0.9])
    mask = pair_mask(z, x, delta_z=0.3, delta_x=0.05)[0]
    assert mask.tolist() == [[False, True, False], [True, False, False], [False, False, False]]


def test_never_paired_with_itself_and_near_mode():
    z, x = _group([0.0, 0.1, 2.0], [0.0, 0.0, 0.0])
    near = pair_mask(z, x, delta_z=0.5, delta_x=1.0, mode="near")[0]
    assert not near.diagonal().any()  # ‖z − z‖² = 0 < δ_z, yet no self-pair
    assert near.tolist() == [[False, True, False], [True, False, False], [False, False, False]]
    far = pair_mask(z, x, delta_z=0.5, delta_x=1.0)[0]
    assert (far == (~near & ~torch.eye(3, dtype=torch.bool))).all()  # the complement, off the diagonal
    with pytest.raises(RecipeError, match="far, near"):
        pair_mask(z, x, 0.5, 1.0, mode="close")


def test_mask_shape_over_groups():
    g = torch.Generator().manual_seed(0)
    z, x = torch.rand(3, 5, 4, generator=g), torch.rand(3, 5, 2, generator=g) * 0.1
    mask = pair_mask(z, x, delta_z=0.2, delta_x=0.05)
    assert mask.shape == (3, 5, 5)
    dz = (z.unsqueeze(2) - z.unsqueeze(1)).square().sum(-1)
    dx = (x.unsqueeze(2) - x.unsqueeze(1)).square().sum(-1)
    assert torch.equal(mask, (dz > 0.2) & (dx < 0.05) & ~torch.eye(5, dtype=torch.bool))


# ----------------------------------------------------------------- synthesize on tiny experts
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Real reach2d demonstrations; prior and state MLPs trained briefly; a 5-step DDIM sampler."""
    demos, _ = record_demos("reach2d", 40, seed=0, history=0, predict=1, execute=1, progress=False)
    normalizers = Normalizers.fit(demos, "action", task_info("reach2d").action_bounds)
    schedule = build_schedule({"schedule": "cosine", "steps": 20})
    torch.manual_seed(0)
    experts = {name: build_expert({"type": "mlp", "conditions": conds, "hidden": [32, 32]}, action_shape=ACTION_SHAPE,
                                  condition_shapes=SHAPES, name=name)
               for name, conds in [("prior", []), ("state", ["observation"]), ("recovery", ["failure"])]}
    rows = TensorDict({"action": normalizers.action.normalize(demos[keys.ACTION_CHUNK]),
                       keys.OBSERVATION: demos[keys.OBSERVATION]}, batch_size=demos.batch_size)
    train = {"steps": 150, "epochs": 1, "batch_size": 64, "lr": 1e-2, "weight_decay": 0.0, "ema": 0.9}
    log = LossLog(tmp_path_factory.mktemp("recovery") / "train_log.csv")
    for i, name in enumerate(("prior", "state")):
        merged, present = merge_rows([rows], list(experts[name].conditions))
        fit_expert(experts[name], merged, present, train, schedule, seed=i, desc=name, log=log, progress=False)
    log.close()
    return demos, normalizers, experts, DDIMSampler(schedule, steps=5)


def _synth(tiny, seed=0, **spec):
    demos, normalizers, experts, sampler = tiny
    spec = {"states": 12, "actions_per_state": 6, "w_s": 0.8, "state_noise": 0.0, "delta_z": 0.3,
            "delta_x": 0.05, "prior": "prior", "state": "state", **spec}
    max_pairs = spec.pop("max_pairs", 200_000)
    return synthesize(experts, spec, demos, feature="action", action_normalizer=normalizers.action,
                      observation_normalizer=normalizers.observation, sampler=sampler, action_shape=ACTION_SHAPE,
                      generator=torch.Generator().manual_seed(seed), max_pairs=max_pairs)


def _pair_distance(rows, normalizers):
    z_a = rows["action"].flatten(1)  # z = action: normalized by the same bounds as the action
    z_f = normalizers.key_feature.normalize(rows[keys.FAILURE_CONDITION])
    return (z_a - z_f).square().sum(-1)


def test_synthesized_rows_satisfy_the_rule_and_stats_agree(tiny):
    rows, stats = _synth(tiny)
    S, A = 12, 6
    assert stats["candidate_pairs"] == S * A * (A - 1)
    assert stats["rows"] == stats["kept_pairs"] == rows.batch_size[0] > 0
    assert stats["kept_fraction"] == pytest.approx(stats["kept_pairs"] / stats["candidate_pairs"])
    assert stats["mode"] == "far" and stats["delta_z"] == 0.3
    distance = _pair_distance(rows, tiny[1])
    assert (distance > 0.3).all()
    assert stats["mean_pair_distance"] == pytest.approx(float(distance.mean()), rel=1e-4)
    assert rows["action"].shape == (stats["rows"], *ACTION_SHAPE) and rows["action"].abs().max() <= 1.0
    json.dumps(stats)  # recorded in RUN/recovery/NAME.json
    # the same generator seed gives the same dataset
    again, _ = _synth(tiny)
    assert torch.equal(again["action"], rows["action"])


def test_near_mode_and_state_threshold(tiny):
    rows, stats = _synth(tiny, mode="near")
    assert stats["mode"] == "near" and (_pair_distance(rows, tiny[1]) < 0.3).all()
    _, at_one_state = _synth(tiny, state_noise=0.0, delta_x=1e-4)
    try:  # noisy copies of a state are rarely that close: few or no pairs survive
        kept_spread = _synth(tiny, state_noise=0.5, delta_x=1e-4)[1]["kept_pairs"]
    except RecipeError as e:  # none at all: the empty dataset is refused, naming data.delta_z
        assert e.key == "data.delta_z"
        kept_spread = 0
    assert kept_spread < 0.2 * at_one_state["kept_pairs"]


def test_max_pairs_subsamples(tiny):
    rows, stats = _synth(tiny, max_pairs=10)
    assert rows.batch_size[0] == stats["rows"] == 10 < stats["kept_pairs"]


def test_impossible_delta_z_raises(tiny):
    # normalized actions lie in [-1, 1]^2: no squared distance exceeds 8
    with pytest.raises(RecipeError, match="delta_z"):
        _synth(tiny, delta_z=9.0)


def test_recipe_pairing_mode_key():
    recipe = load_recipe("recipes/reach2d/ccdp_not.yaml")
    assert recipe.experts["near"]["data"]["mode"] == "near"
    assert load_recipe("recipes/reach2d/ccdp.yaml").experts["recovery"]["data"]["mode"] == "far"
    with pytest.raises(RecipeError, match=r"experts\.near\.data\.mode"):
        load_recipe("recipes/reach2d/ccdp_not.yaml", overrides=["experts.near.data.mode=close"])


# ----------------------------------------------------------------- zero failures = the failure-free graph
def _policy(tiny, graph, seed):
    _, normalizers, experts, sampler = tiny
    info = task_info("reach2d")
    low, high = info.action_bounds
    return CCDPPolicy(compose(graph, experts), sampler, normalizers.action, predict=1, execute=1,
                      action_low=low, action_high=high, seed=seed)


def test_zero_failures_sample_exactly_as_the_failure_free_graph(tiny):
    env = TransformedEnv(make_env("reach2d", batch_size=6, seed=3, max_attempts=3), FailureMemory("action", 2, 4))
    td = env.reset()
    assert not td[keys.FAILURE_MASK].any()
    with_memory = _policy(tiny, GRAPH_WITH_FAILURES, seed=11)(td.clone())
    without = _policy(tiny, GRAPH_WITHOUT, seed=11)(td.clone())
    assert torch.equal(with_memory[keys.ACTION_CHUNK], without[keys.ACTION_CHUNK])
    assert torch.equal(with_memory[keys.ACTION], without[keys.ACTION])
    # and the comparison can fail: one recorded failure changes the samples of that element only
    failed = td.clone()
    failed[keys.FAILURE_FEATURES][0, 0] = torch.tensor([0.65, 0.65])
    failed[keys.FAILURE_MASK][0, 0] = True
    changed = _policy(tiny, GRAPH_WITH_FAILURES, seed=11)(failed)
    assert not torch.equal(changed[keys.ACTION_CHUNK][0], without[keys.ACTION_CHUNK][0])
    assert torch.equal(changed[keys.ACTION_CHUNK][1:], without[keys.ACTION_CHUNK][1:])


def test_a_chunk_s_key_feature_comes_from_the_demos_or_from_the_task_s_model():
    """final_state of synthesized chunks: the nearest demonstration's; of a chunk alone (no demos, the candidates'
    rejection): the task's model where it has one (OP: the release point), else refused naming the key."""
    from ccdp.tasks.key_features import synthetic_key_feature

    chunks = torch.rand(5, 8, 3)
    demos = TensorDict({keys.ACTION_CHUNK: chunks.flip(0), keys.FINAL_STATE: torch.arange(10.0).view(5, 2)}, [5])
    assert torch.equal(synthetic_key_feature("final_state", chunks, demos), demos[keys.FINAL_STATE].flip(0))
    assert torch.equal(synthetic_key_feature("final_state", chunks, None, "object_packing"), chunks[:, -1, :2])
    for name, task in (("final_state", "door_opening"), ("primitive", "button_pressing")):
        with pytest.raises(RecipeError) as info:
            synthetic_key_feature(name, chunks, None, task)
        assert info.value.key == "failures.feature" and repr(task) in info.value.message
