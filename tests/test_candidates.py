"""Candidate chunks (recipe ``candidates``, ccdp/candidates.py): rejection against the failure memory, ranking."""

from pathlib import Path

import pytest
import torch
from torchrl.envs import TransformedEnv

from ccdp import keys
from ccdp.demos.dataset import record_demos
from ccdp.errors import RecipeError
from ccdp.evaluate.metrics import episode_metrics
from ccdp.experts import Normalizer
from ccdp.policy.memory import FailureMemory
from ccdp.config.load import load_recipe
from ccdp.policy.candidates import CandidateSelector, DenoisingRank
from ccdp.runs.loading import TrainedRun
from ccdp.policy.assembly import build_policy
from ccdp.tasks import make_env
from ccdp.runs.normalizers import Normalizers
from ccdp.runs.loading import build_networks

ROOT = Path(__file__).resolve().parents[1]


def identity_selector(count=3, delta_z=1.0):
    unit = Normalizer(1).fit(torch.tensor([[-1.0], [1.0]]))  # [-1, 1] -> itself
    return CandidateSelector(count, delta_z, lambda chunks: chunks.flatten(1), unit)


def test_keeps_the_first_candidate_clear_of_every_failure_else_the_farthest():
    rejection = identity_selector()
    failures = torch.tensor([[[0.0], [0.0]], [[0.0], [0.9]], [[0.0], [0.0]]])  # [scenes 3, M 2, d_z 1]
    mask = torch.tensor([[True, False], [True, True], [False, False]])
    counts = rejection.counts(mask)
    assert counts.tolist() == [3, 3, 1]
    chunks = torch.tensor([0.5, 1.2, -2.0,     # scene 0: 0.5 is within 1 of 0; 1.2 is not (first clear one)
                           0.1, -0.6, 0.8,     # scene 1: all within 1 of {0, 0.9}; -0.6 is farthest
                           0.0]).reshape(-1, 1, 1)  # scene 2: nothing recorded, its one chunk
    kept = rejection.choose(chunks, counts, failures, mask)
    assert kept.tolist() == [1, 4, 6]
    assert rejection.last_all_repeat.tolist() == [False, True, False]
    unit = rejection.feature_normalizer
    farthest = CandidateSelector(3, 1.0, lambda chunks: chunks.flatten(1), unit, keep="farthest")
    assert farthest.choose(chunks, counts, failures, mask).tolist() == [2, 4, 6]  # -2.0 lies 2 from 0
    rank = DenoisingRank(torch.nn.Identity(), torch.ones(10))
    likely = CandidateSelector(3, 1.0, lambda chunks: chunks.flatten(1), unit, keep="likely", rank=rank)
    errors = torch.tensor([0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0])  # scene 0's -2.0 is clear but less likely
    assert likely.choose(chunks, counts, failures, mask, errors).tolist() == [1, 4, 6]
    errors[2] = -1.0  # now the most likely clear candidate
    assert likely.choose(chunks, counts, failures, mask, errors).tolist() == [2, 4, 6]


def test_backward_coherence_keeps_the_candidate_closest_to_what_the_previous_chunk_planned():
    """BID's backward criterion: the overlapping waypoints (L - p of them) compared, the nearer ones weigh more."""
    from ccdp.policy.candidates import backward_coherence

    previous = torch.tensor([[[9.0], [9.0], [1.0], [2.0]]]).expand(3, 4, 1)  # p = 2 executed; planned 1, 2 next
    chunks = torch.tensor([[[1.0], [2.0], [5.0], [5.0]],    # follows the plan: 0
                           [[1.0], [3.0], [0.0], [0.0]],    # off by 1 at the second overlapping waypoint: 0.5
                           [[2.0], [2.0], [0.0], [0.0]]])   # off by 1 at the first: 1
    errors = backward_coherence(chunks, previous, execute=2, decay=0.5)
    assert errors.tolist() == [0.0, 0.5, 1.0]
    coherent = CandidateSelector(3, 1.0, None, Normalizer(1), keep="coherent")
    counts, mask = torch.tensor([3]), torch.zeros(1, 1, dtype=torch.bool)
    assert coherent.choose(chunks, counts, torch.zeros(1, 1, 1), mask, errors.flip(0)).tolist() == [2]


def bartender_bid_policy():
    recipe = load_recipe(ROOT / "recipes" / "bartender" / "dp_bid.yaml", overrides=["sampler={type: ddim, steps: 2}"])
    demos, _ = record_demos("bartender", 2, seed=0, **recipe.horizon.as_dict(), progress=False)
    env = make_env("bartender")
    normalizers = Normalizers.fit(demos, recipe.failures["feature"], (env.action_low, env.action_high))
    return recipe, build_policy(TrainedRun(ROOT, recipe, build_networks(recipe), normalizers), seed=0)


def test_the_bid_recipe_keeps_each_scene_s_most_coherent_chunk_alone_or_in_a_batch():
    """recipes/bartender/dp_bid.yaml: from a scene's second chunk on, the kept chunk is the candidate nearest to the
    previous chunk's unexecuted waypoints; a scene's chunks do not depend on the batch it is rolled out in."""
    from ccdp.policy.candidates import backward_coherence

    recipe, policy = bartender_bid_policy()
    assert recipe.candidates["keep"] == "coherent" and policy.candidates.decay == 0.5
    chosen = []
    original = policy.candidates.choose

    def spy(chunks, counts, failures, mask, errors=None):
        kept = original(chunks, counts, failures, mask, errors)
        chosen.append((chunks.clone(), kept.clone(), None if errors is None else errors.clone()))
        return kept
    policy.candidates.choose = spy
    from ccdp.evaluate.rollout import make_eval_env

    batch = make_eval_env(recipe, 4, seed=0, split="val").rollout(3, policy, break_when_any_done=False)
    (first, kept0, errors0), (second, kept1, errors1) = chosen[0], chosen[1]
    assert kept0.tolist() == [0, 8, 16, 24] and not errors0.any()  # no previous chunk: the first candidate
    normalize = policy.action_normalizer.normalize
    previous = normalize(first[kept0]).repeat_interleave(8, 0)
    expected = backward_coherence(normalize(second), previous, recipe.horizon.execute, 0.5)
    assert torch.allclose(errors1, expected)
    assert kept1.tolist() == [8 * b + int(expected[8 * b: 8 * b + 8].argmin()) for b in range(4)]
    policy.candidates.choose = original
    policy.reseed(0)
    alone = make_eval_env(recipe, 1, seed=0, split="val", first_episode=2).rollout(3, policy,
                                                                                   break_when_any_done=False)
    assert torch.equal(alone[keys.ACTION_CHUNK][0], batch[keys.ACTION_CHUNK][2])


def reach2d_policy(candidates=None):
    overrides = ["sampler={type: ddim, steps: 4}"] + ([f"candidates={candidates}"] if candidates else [])
    recipe = load_recipe(ROOT / "recipes" / "reach2d" / "ccdp.yaml", overrides=overrides)
    demos, _ = record_demos("reach2d", 8, seed=0, progress=False)
    env = make_env("reach2d")
    normalizers = Normalizers.fit(demos, recipe.failures["feature"], (env.action_low, env.action_high))
    return recipe, normalizers, build_policy(TrainedRun(ROOT, recipe, build_networks(recipe), normalizers), seed=0)


def rollout(recipe, policy, scenes, first_episode=0, steps=5):
    env = TransformedEnv(make_env("reach2d", batch_size=scenes, first_episode=first_episode),
                         FailureMemory(recipe.failures["feature"], 2, recipe.failures["max_failures"]))
    return env.rollout(steps, policy, break_when_any_done=False)


def test_an_untrained_policy_with_candidates_repeats_no_failure_without_them_it_does():
    recipe, normalizers, plain = reach2d_policy()
    _, _, rejecting = reach2d_policy(candidates="{count: 64}")
    delta_z = recipe.failures["delta_z"]
    counts = {}
    for name, policy in (("plain", plain), ("rejecting", rejecting)):
        metrics = episode_metrics(rollout(recipe, policy, 16), delta_z, normalizers.key_feature)
        counts[name] = (int(metrics["repeats"].sum()), int(metrics["after_failure"].sum()))
    assert counts["plain"][0] > 0 and counts["rejecting"][1] > 0  # both met failures; the plain policy repeated
    assert counts["rejecting"][0] == 0


def test_an_episode_draws_the_same_chunks_alone_or_in_a_batch_with_candidates():
    recipe, _, policy = reach2d_policy(candidates="{count: 8, keep: likely, expert: state, when: always}")
    alone = rollout(recipe, policy, 1, first_episode=3, steps=3)
    policy.reseed(0)
    batch = rollout(recipe, policy, 5, steps=3)
    assert torch.equal(alone[keys.ACTION_CHUNK][0], batch[keys.ACTION_CHUNK][3])


def test_the_ranking_prefers_the_chunk_the_expert_finds_likely():
    """An exact-score expert of N(0, 0.1² I): its denoising error is lower for a chunk at the mode."""
    from ccdp.diffusion import NoiseSchedule

    schedule = NoiseSchedule.cosine(100)
    abar = schedule.alphas_cumprod

    class Gaussian(torch.nn.Module):  # ε*(x_t, t) of data N(0, s² I)
        in_keys = []

        def forward(self, td):
            t = td[keys.TIMESTEP]
            a = abar[t].reshape(-1, 1, 1)
            td[keys.EPS] = (1 - a).sqrt() * td[keys.NOISY_ACTION] / (a * 0.01 + (1 - a))
            return td

    from tensordict import TensorDict
    rank = DenoisingRank(Gaussian(), abar, noise_levels=5)
    chunks = torch.tensor([[[0.0, 0.0]], [[0.5, -0.5]], [[0.05, 0.0]]])
    errors = rank(TensorDict({}, batch_size=[3]), chunks)
    assert errors.argmin() == 0 and errors[1] > errors[2] > errors[0]


@pytest.mark.parametrize("value, key, words", [
    ("{count: 0}", "candidates.count", ">= 1"), ("{count: many}", "candidates.count", "integer"),
    ("{reject: true}", "candidates.count", "required"),
    ("{count: 4, keep: likely, expert: critic}", "candidates.expert", "no expert"),
    ("{count: 4, keep: likely}", "candidates.expert", "give expert"),
    ("{count: 4, expert: state}", "candidates.expert", "give expert"),
    ("{count: 4, keep: farthest, reject: false}", "candidates.keep", "reject: true"),
    ("{count: 4, keep: best}", "candidates.keep", "one of"),
    ("{count: 4, when: sometimes}", "candidates.when", "one of"), ("{count: 4, reject: 1}", "candidates.reject", "true or false"),
    # reach2d's chunk is one waypoint, all executed: nothing of the previous chunk to be coherent with
    ("{count: 4, keep: coherent}", "candidates.keep", "needs horizon.predict > horizon.execute (here 1 and 1)"),
    ("{count: 4, decay: 0.5}", "candidates.decay", "with keep: first"),
])
def test_a_bad_candidates_section_names_the_key(value, key, words):
    with pytest.raises(RecipeError) as info:
        load_recipe(ROOT / "recipes" / "reach2d" / "ccdp.yaml", overrides=[f"candidates={value}"])
    assert info.value.key == key and words in info.value.message


def test_the_shipped_door_opening_recipe_keeps_the_chunk_its_graph_finds_most_likely():
    """recipes/door_opening/ccdp.yaml as the README shows it: candidates: {count: 8, keep: likely, expert: graph}."""
    recipe = load_recipe(ROOT / "recipes" / "door_opening" / "ccdp.yaml", overrides=["sampler={type: ddim, steps: 2}"])
    assert recipe.candidates == {"count": 8, "reject": True, "keep": "likely", "expert": "graph", "noise_levels": 5,
                                 "when": "after_failure"}
    demos, _ = record_demos("door_opening", 2, seed=0, **recipe.horizon.as_dict(), progress=False)
    env = make_env("door_opening")
    normalizers = Normalizers.fit(demos, recipe.failures["feature"], (env.action_low, env.action_high))
    policy = build_policy(TrainedRun(ROOT, recipe, build_networks(recipe), normalizers), seed=0)
    assert policy.candidates.rank.expert is policy.eps  # ranked by the composed ε̂, failure terms included
    memory = FailureMemory(recipe.failures["feature"], 24, recipe.failures["max_failures"])
    td = TransformedEnv(make_env("door_opening", batch_size=3), memory).reset()
    failed = torch.zeros(8, 3)  # scene 0 recorded one failed chunk: 8 waypoints at the origin
    td[keys.FAILURE_FEATURES][0, 0] = failed.flatten()
    td[keys.FAILURE_MASK][0, 0] = True
    out = policy(td)
    assert out[keys.ACTION_CHUNK].shape == (3, 8, 3)
    # the chunk's cost: scene 0 drew 8 candidates of 2 DDIM steps each and ranked them (5 noise levels, in
    # antithetic pairs); the scenes without a failure drew one chunk
    assert out[keys.EVALUATIONS].flatten().tolist() == [8 * 2 + 8 * 2 * 5, 2, 2]
    z = normalizers.key_feature.normalize
    distance = (z(out[keys.ACTION_CHUNK][0].flatten()) - z(failed.flatten())).square().sum()
    assert bool(policy.candidates.last_all_repeat[0]) or distance >= recipe.failures["delta_z"]


def test_the_rejection_radius_is_the_memory_s_unless_the_section_sets_its_own():
    recipe, _, policy = reach2d_policy(candidates="{count: 4}")
    assert policy.candidates.delta_z == recipe.failures["delta_z"]
    _, _, policy = reach2d_policy(candidates="{count: 4, delta_z: 0.05}")
    assert policy.candidates.delta_z == 0.05


def test_object_packing_candidates_with_reject_drop_a_release_where_a_placement_failed():
    """recipes/object_packing/ccdp.yaml with ``candidates.reject=true`` (README, Recipes): its candidates drop every
    chunk whose release point (OP's model of where the cube ends: the key feature final_state) lies within δ_z of
    a recorded failure."""
    recipe = load_recipe(ROOT / "recipes" / "object_packing" / "ccdp.yaml",
                         overrides=["sampler={type: ddim, steps: 2}", "candidates.reject=true"])
    assert recipe.candidates["reject"] and recipe.failures["feature"] == "final_state"
    demos, _ = record_demos("object_packing", 2, seed=0, **recipe.horizon.as_dict(), progress=False)
    env = make_env("object_packing")
    normalizers = Normalizers.fit(demos, recipe.failures["feature"], (env.action_low, env.action_high))
    policy = build_policy(TrainedRun(ROOT, recipe, build_networks(recipe), normalizers), seed=0)
    td = TransformedEnv(make_env("object_packing", batch_size=4), FailureMemory("final_state", 2, 8)).reset()
    chosen = policy(td.clone())[keys.ACTION_CHUNK]  # no failure yet
    failed = torch.as_tensor(env.predict_final_state(chosen.double().numpy()), dtype=torch.float32)
    td[keys.FAILURE_FEATURES][:, 0] = failed  # each scene's chosen chunk failed where it released
    td[keys.FAILURE_MASK][:, 0] = True
    policy.reseed(0)  # the same noise: the same candidates are drawn again
    again = policy(td)[keys.ACTION_CHUNK]
    rest = torch.as_tensor(env.predict_final_state(again.double().numpy()), dtype=torch.float32)
    z = normalizers.key_feature.normalize
    assert not policy.candidates.last_all_repeat.any()
    assert ((z(rest) - z(failed)).square().sum(-1) >= recipe.failures["delta_z"]).all()
