"""object_packing (OP): cubes really drop and stack; a full basket fails for its physical reason (no room)."""

import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import ccdp.tasks.object_packing as op
from ccdp import keys
from ccdp.tasks.demonstrator import ScriptedDemonstrator

RELEASE_Z = op.RIM_Z + op.OBJECT_HALF + 0.02  # 2 cm above the rim


def chunk_to(env, i, xy, release_z=RELEASE_Z):
    """A place trajectory [8, 3] from scene i's current cube to ``xy`` (released at ``release_z``)."""
    spot = env.object_position(i, min(int(env.current[i]), env.num_objects - 1))
    return op.place_trajectory(spot, np.asarray(xy, dtype=float), release_z, env.predict_len)


def step(env, td, chunks):
    td[keys.ACTION] = torch.as_tensor(np.asarray(chunks), dtype=torch.float32)
    return env.step(td)["next"]


def flag(td, key):
    return td[key].reshape(-1).numpy()


def fill(env, i, counts):
    """Pack ``counts[b]`` cubes into basket b of scene i (through execute: real drops)."""
    for b, n in enumerate(counts):
        for _ in range(n):
            env.execute(i, chunk_to(env, i, op.BASKETS[b]))
            assert env.last[i].verdict == "packed"
    np.testing.assert_array_equal(env.fills(i), counts)


def test_mjcf_matches_the_module_constants():
    env = op.ObjectPacking(batch_size=1)
    model = env.models[0]
    for b, centre in enumerate(op.BASKETS):
        np.testing.assert_allclose(model.body(f"basket_{b}").pos[:2], centre)
        floor = model.geom(f"basket_{b}_floor")
        assert floor.pos[2] + floor.size[2] == pytest.approx(op.FLOOR_Z)
        wall = model.geom(f"basket_{b}_wall_xp")
        assert wall.pos[0] - wall.size[0] == pytest.approx(op.INTERIOR_HALF)
        assert wall.pos[2] + wall.size[2] == pytest.approx(op.RIM_Z)
    for name in op.OBJECT_NAMES:
        np.testing.assert_allclose(model.geom(name).size, op.OBJECT_HALF)
    assert model.ngravcomp == op.NUM_OBJECTS  # runtime gravcomp changes need the compiled count
    assert op.RIM_Z - op.FLOOR_Z == pytest.approx(op.CAPACITY * 2 * op.OBJECT_HALF + 0.01)  # four fit, 1 cm spare
    assert np.all(np.diff(op.BASKET_DISTANCES) > 0.15)  # nearest first, clearly apart


def test_a_placement_into_a_free_basket_drops_and_stacks():
    """Scene b places into basket b: the cube falls onto the floor, the next cube is grasped; twice stacks two."""
    env = op.ObjectPacking(batch_size=3, seed=0)
    td = env.reset()
    for layer in range(2):
        spots = [env.scenarios[i]["spots"][int(env.current[i])] for i in range(3)]
        td = step(env, td, [chunk_to(env, i, op.BASKETS[i]) for i in range(3)])
        for i in range(3):
            placement = env.last[i]
            assert placement.verdict == "packed" and placement.basket == i and not placement.guarded
            z = op.FLOOR_Z + op.OBJECT_HALF + layer * 2 * op.OBJECT_HALF
            np.testing.assert_allclose(placement.final, np.r_[op.BASKETS[i], z], atol=3e-3)
            assert 40 < placement.settle_steps < op.MAX_SETTLE_STEPS  # it fell and came to rest (island asleep)
            outcome = env.outcome(i)
            assert outcome.subgoal_reached and outcome.attempt_over and not outcome.success and not outcome.failure
            np.testing.assert_allclose(outcome.final_state, placement.final[:2])  # z = where it came to rest (x, y)
            np.testing.assert_allclose(td[keys.FINAL_STATE][i].numpy(), placement.final[:2], atol=1e-6)
            assert env.current[i] == layer + 1
            nxt = env.scenarios[i]["spots"][layer + 1]  # the next cube, held at its spot
            held = np.tile(np.r_[nxt, op.OBJECT_HALF], 2)
            np.testing.assert_allclose(td[keys.OBSERVATION][i].numpy(), held, atol=1e-6)
            assert not np.allclose(nxt, spots[i])
        np.testing.assert_array_equal(flag(td, keys.ATTEMPT), layer + 1)
        assert flag(td, keys.SUBGOAL_REACHED).all() and not flag(td, keys.FAILURE).any()  # a sub-goal, no failure
        assert not flag(td, keys.SUCCESS).any() and not flag(td, "done").any()
    assert [list(env.fills(i)) for i in range(3)] == [[2, 0, 0], [0, 2, 0], [0, 0, 2]]


def test_a_fifth_cube_has_no_room_below_the_rim_and_goes_back():
    env = op.ObjectPacking(batch_size=1, seed=1)
    td = env.reset()
    fill(env, 0, (4, 0, 0))
    top = env.object_position(0, 3)
    assert top[2] + op.OBJECT_HALF < op.RIM_Z - 0.005  # the fourth cube's top is below the rim
    before = env.observe(0)
    nxt = step(env, td, [chunk_to(env, 0, op.BASKETS[0])])
    placement = env.last[0]
    assert placement.verdict == "above_rim" and placement.basket == -1
    # physically: it rests on the stack, centre at 4 cubes + half a cube above the floor, over the rim
    np.testing.assert_allclose(placement.final, np.r_[op.BASKETS[0], op.FLOOR_Z + 9 * op.OBJECT_HALF], atol=3e-3)
    assert placement.final[2] > op.RIM_Z
    assert flag(nxt, keys.FAILURE).all() and not flag(nxt, keys.SUCCESS).any() and not flag(nxt, "done").any()
    np.testing.assert_allclose(nxt[keys.FINAL_STATE][0].numpy(), op.BASKETS[0], atol=3e-3)  # the full basket's (x, y)
    outcome = env.outcome(0)
    assert outcome.failure and outcome.implicit_ok is None and not outcome.subgoal_reached
    # the same cube is back at its spot: the robot sees exactly what it saw before the attempt
    assert env.current[0] == 4
    np.testing.assert_allclose(nxt[keys.OBSERVATION][0].numpy(), before, atol=1e-6)
    np.testing.assert_array_equal(env.fills(0), (4, 0, 0))
    np.testing.assert_array_equal(flag(nxt, keys.ATTEMPT), 1)  # (fill() bypassed the env step)
    # lowering the cube deep into the full basket: the guarded carry stops on the stack, same failure
    env.execute(0, chunk_to(env, 0, op.BASKETS[0], release_z=0.05))
    deep = env.last[0]
    assert deep.guarded and deep.verdict == "above_rim"
    assert deep.released_at[2] > op.FLOOR_Z + 9 * op.OBJECT_HALF - 0.005
    assert np.isfinite(env.datas[0].qpos).all()
    np.testing.assert_array_equal(env.fills(0), (4, 0, 0))
    # the demonstrator, which reads the fills from the simulation, never picks the full basket
    modes = [env.demonstrate(0, 8).mode for _ in range(300)]
    assert 0 not in modes and abs(np.mean(np.array(modes) == 1) - 0.75) < 4 * math.sqrt(0.75 * 0.25 / 300)


def test_placements_off_every_basket_fail():
    env = op.ObjectPacking(batch_size=4, seed=2)
    td = env.reset()
    targets = [
        (0.20, 0.25),  # the bare table, between the waiting area and the baskets
        (0.85, 0.20),  # the table's far side
        (op.BASKETS[1, 0] + op.INTERIOR_HALF + 0.012, op.BASKETS[1, 1]),  # onto a wall: it topples off
        (op.BASKETS[2, 0], op.BASKETS[2, 1] - 0.12),  # beside a basket
    ]
    nxt = step(env, td, [chunk_to(env, i, xy) for i, xy in enumerate(targets)])
    assert flag(nxt, keys.FAILURE).all() and not flag(nxt, keys.SUCCESS).any()
    for i in range(4):
        placement = env.last[i]
        assert placement.verdict == "off_basket", (i, placement)
        assert placement.final[2] == pytest.approx(op.OBJECT_HALF, abs=2e-3)  # lying on the table
        assert env.outcome(i).implicit_ok is None
        assert env.current[i] == 0 and env.fills(i).sum() == 0
    # carried low along the table into a basket's wall: the guard stops it at the wall and lets it go there
    spot = env.object_position(0, 0)
    env.execute(0, np.linspace(spot, np.r_[op.BASKETS[0], op.OBJECT_HALF + 0.005], 8))
    assert env.last[0].guarded and env.last[0].verdict == "off_basket"
    assert np.linalg.norm(env.last[0].released_at[:2] - op.BASKETS[0]) > op.INTERIOR_HALF + op.OBJECT_HALF


def test_implicit_objective_on_hand_made_cases():
    assert op.nearest_free(np.array([0, 0, 0])) == 0
    assert op.nearest_free(np.array([4, 1, 0])) == 1
    assert op.nearest_free(np.array([4, 4, 3])) == 2
    assert op.nearest_free(np.array([4, 4, 4])) == -1
    env = op.ObjectPacking(batch_size=4, seed=3)
    td = env.reset()
    fill(env, 2, (4, 0, 0))
    fill(env, 3, (4, 0, 0))
    # scenes 0, 1: empty baskets, into the nearest / not the nearest; scenes 2, 3: basket 0 full, into the
    # next nearest / not the next nearest
    baskets = [0, 1, 1, 2]
    expected = [True, False, True, False]
    nxt = step(env, td, [chunk_to(env, i, op.BASKETS[b]) for i, b in enumerate(baskets)])
    for i in range(4):
        outcome = env.outcome(i)
        assert outcome.subgoal_reached and outcome.implicit_ok is expected[i], i
    np.testing.assert_array_equal(flag(nxt, keys.IMPLICIT_OK), expected)
    assert flag(nxt, keys.IMPLICIT_COUNTS).all() and flag(nxt, keys.SUBGOAL_REACHED).all()
    # into the full basket (scene 2) and off every basket (scene 0): failures, which do not count
    targets = [(0.2, 0.25), op.BASKETS[1], op.BASKETS[0], op.BASKETS[2]]
    nxt = step(env, nxt, [chunk_to(env, i, xy) for i, xy in enumerate(targets)])
    for i in (0, 2):
        assert env.outcome(i).failure and env.outcome(i).implicit_ok is None
    np.testing.assert_array_equal(flag(nxt, keys.IMPLICIT_COUNTS), [False, True, False, True])
    np.testing.assert_array_equal(flag(nxt, keys.SUBGOAL_REACHED), [False, True, False, True])
    # (a failure's flag is the neutral True; scene 3, fills (4, 0, 1): basket 1 is still the nearest free one)
    np.testing.assert_array_equal(flag(nxt, keys.IMPLICIT_OK), [True, False, True, False])


def test_demonstrator_frequencies_match_its_spec():
    rng = np.random.default_rng(0)
    n = 4000
    for fills, expected in [((0, 0, 0), op.DEMO_WEIGHTS), ((4, 0, 0), (0.0, 0.75, 0.25)),
                            ((3, 4, 1), (6 / 7, 0.0, 1 / 7)), ((4, 4, 0), (0.0, 0.0, 1.0))]:
        counts = np.bincount([op.choose_basket(np.array(fills), rng) for _ in range(n)], minlength=3)
        sigma = np.sqrt(np.asarray(expected) * (1 - np.asarray(expected)) / n)
        assert np.all(np.abs(counts / n - expected) <= 4 * sigma + 1e-12), (fills, counts / n)
    # the recorded demonstrations (four cubes, demo_args): no basket is ever full, so the labels follow DEMO_WEIGHTS
    env = op.ObjectPacking(batch_size=16, seed=4, **op.ObjectPacking.demo_args)
    td = env.reset()
    modes = []
    for placement in range(op.CAPACITY):
        assert all((env.fills(i) < op.CAPACITY).all() for i in range(16))
        td = ScriptedDemonstrator(env)(td)
        modes.append(td[keys.MODE].numpy())
        td = env.step(td)["next"]
        np.testing.assert_array_equal(flag(td, keys.SUCCESS), placement == op.CAPACITY - 1)
    frequencies = np.bincount(np.concatenate(modes), minlength=3) / (16 * op.CAPACITY)
    assert np.all(np.abs(frequencies - op.DEMO_WEIGHTS) < 4 * np.sqrt(op.DEMO_WEIGHTS * (1 - op.DEMO_WEIGHTS) / 64))
    assert flag(td, "terminated").all() and all(env.fills(i).sum() == op.CAPACITY for i in range(16))


def test_demonstrations_always_succeed_and_end_four_four_four():
    B = 6
    env = op.ObjectPacking(batch_size=B, seed=5)
    td = env.reset()
    demo = ScriptedDemonstrator(env)
    for placement in range(op.NUM_OBJECTS):
        td = demo(td)
        modes = td[keys.MODE].numpy().copy()
        td = env.step(td)["next"]
        assert all(env.last[i].verdict == "packed" for i in range(B)), placement
        np.testing.assert_array_equal([env.last[i].basket for i in range(B)], modes)  # the label is the basket
        np.testing.assert_array_equal(flag(td, keys.ATTEMPT), placement + 1)
        np.testing.assert_array_equal(flag(td, keys.SUBGOALS), placement + 1)
        last = placement == op.NUM_OBJECTS - 1
        np.testing.assert_array_equal(flag(td, keys.SUCCESS), last)
        np.testing.assert_array_equal(flag(td, "terminated"), last)
        assert not flag(td, keys.FAILURE).any()
        assert all(env.outcome(i).success == last for i in range(B))
    for i in range(B):
        np.testing.assert_array_equal(env.fills(i), (4, 4, 4))
        heights = np.sort([env.object_position(i, k)[2] for k in range(op.NUM_OBJECTS)])
        np.testing.assert_allclose(heights, np.repeat(op.FLOOR_Z + op.OBJECT_HALF * np.arange(1, 8, 2), 3), atol=3e-3)


def test_budget_is_calibrated_for_a_dp_that_ignores_its_failures():
    assert op.ObjectPacking.default_budget == 20
    # the exact formula, checked where it has a closed form: 12 uniform picks, 4 each
    uniform = op.ignoring_failures_success((1 / 3, 1 / 3, 1 / 3), 12)
    assert uniform == pytest.approx(math.factorial(12) / math.factorial(4) ** 3 / 3 ** 12)
    dp = op.ignoring_failures_success(tuple(op.DEMO_WEIGHTS), op.ObjectPacking.default_budget)
    assert 0.08 < dp < 0.13  # the paper's DP: 10 %
    # ... and against a Monte Carlo of i.i.d. picks
    rng = np.random.default_rng(0)
    picks = rng.choice(3, p=op.DEMO_WEIGHTS, size=(20000, op.ObjectPacking.default_budget))
    counts = np.stack([(picks == b).sum(1) for b in range(3)], 1)
    assert abs((counts >= op.CAPACITY).all(1).mean() - dp) < 0.01


def test_truncates_at_the_budget():
    env = op.ObjectPacking(batch_size=1, seed=6, max_attempts=3)
    td = env.reset()
    for attempt in range(1, 4):
        td = step(env, td, [chunk_to(env, 0, (0.2, 0.25))])
        assert flag(td, keys.FAILURE).all()
        np.testing.assert_array_equal(flag(td, "truncated"), attempt == 3)
        np.testing.assert_array_equal(flag(td, "done"), attempt == 3)


@pytest.mark.parametrize("batch", [1, 8])
def test_specs(batch):
    env = op.ObjectPacking(batch_size=batch, seed=0)
    check_env_specs(env, seed=0)
    assert env.action_spec.shape[-2:] == (8, 3)
    assert env.observation_spec[keys.OBSERVATION].shape[-1] == 6
    assert env.observation_spec[keys.FINAL_STATE].shape[-1] == 2
    assert keys.HISTORY not in env.observation_spec.keys()


def test_scenarios_repeat_and_do_not_depend_on_the_batch_size():
    def spots(batch, seed, resets=1):
        env = op.ObjectPacking(batch_size=batch, seed=seed)
        for _ in range(resets):
            env.reset()
        return {e: s["spots"] for e, s in env.scenario_log.items()}

    one = spots(1, 7, resets=4)  # episodes 0..3 in one scene
    four = spots(4, 7)  # episodes 0..3 side by side
    assert sorted(one) == sorted(four) == [0, 1, 2, 3]
    for e in range(4):
        np.testing.assert_array_equal(one[e], four[e])
    again = spots(4, 7)
    other = spots(4, 8)
    assert all(np.array_equal(four[e], again[e]) for e in range(4))
    assert not any(np.array_equal(four[e], other[e]) for e in range(4))
    for s in four.values():  # in the waiting area, apart
        assert np.all((s >= op.AREA_LOW) & (s <= op.AREA_HIGH))
        gaps = np.linalg.norm(s[:, None] - s[None], axis=-1) + np.eye(len(s))
        assert gaps.min() >= op.MIN_SPACING


def test_demo_rollouts_repeat_bit_for_bit():
    def run(seed):
        env = op.ObjectPacking(batch_size=2, seed=seed)
        td = env.reset()
        finals = []
        for _ in range(3):
            td = env.step(ScriptedDemonstrator(env)(td))["next"]
            finals.append(td[keys.FINAL_STATE].numpy())
        return np.stack(finals)

    np.testing.assert_array_equal(run(9), run(9))


def test_observation_hides_the_fills():
    """Before and after packing four cubes into basket 0 the observation is only a spot (no count, no fill)."""
    env = op.ObjectPacking(batch_size=1, seed=10)
    td = env.reset()
    spot = np.r_[env.scenarios[0]["spots"][0], op.OBJECT_HALF]
    np.testing.assert_allclose(td[keys.OBSERVATION][0].numpy(), np.tile(spot, 2), atol=1e-6)
    fill(env, 0, (4, 0, 0))
    spot = np.r_[env.scenarios[0]["spots"][4], op.OBJECT_HALF]
    np.testing.assert_allclose(env.observe(0), np.tile(spot, 2), atol=1e-9)


def test_never_retrying_a_failed_basket_always_packs_within_the_budget():
    """DP*-like: uniform among the baskets not yet failed (read from the failures' final states): 12 + at most 2."""
    B = 8
    env = op.ObjectPacking(batch_size=B, seed=12)
    rng = np.random.default_rng(0)
    td = env.reset()
    failed = [set() for _ in range(B)]
    for attempt in range(1, env.max_attempts + 1):
        chunks = []
        for i in range(B):
            allowed = [b for b in range(3) if b not in failed[i]]
            chunks.append(chunk_to(env, i, op.BASKETS[rng.choice(allowed)]))
        td = step(env, td, chunks)
        for i in np.flatnonzero(flag(td, keys.FAILURE)):
            final = td[keys.FINAL_STATE][i].numpy()
            assert env.last[i].final[2] > op.RIM_Z and op.over_shaft(final).sum() == 1  # z names the full basket
            failed[i].add(int(np.flatnonzero(op.over_shaft(final))[0]))
        if flag(td, "done").all():
            break
    assert flag(td, keys.SUCCESS).all() and attempt <= op.NUM_OBJECTS + 2
    assert all(len(f) <= 2 for f in failed)


def test_key_feature_of_a_full_basket_failure_covers_that_basket_only():
    """z = (x, y) where the cube came to rest: within delta_z = 0.3 (normalized over the demonstrations, as
    the failure memory and the recovery synthesis measure it) of every demonstrated placement into the same
    basket and of none into another (with the height in z, no demonstrated placement was within delta_z)."""
    from ccdp.experts import Normalizer

    env = op.ObjectPacking(batch_size=12, seed=13, **op.ObjectPacking.demo_args)
    td = env.reset()
    finals, modes = [], []
    for _ in range(op.CAPACITY):
        td = ScriptedDemonstrator(env)(td)
        modes.append(td[keys.MODE].numpy().copy())
        td = env.step(td)["next"]
        finals.append(td[keys.FINAL_STATE].numpy())
    finals, modes = torch.as_tensor(np.concatenate(finals)), np.concatenate(modes)
    assert set(modes) == {0, 1, 2}
    norm = Normalizer(2).fit(finals)
    full = op.ObjectPacking(batch_size=op.NUM_BASKETS, seed=14)
    nxt = full.reset()
    for b in range(op.NUM_BASKETS):
        fill(full, b, [op.CAPACITY if c == b else 0 for c in range(op.NUM_BASKETS)])
    nxt = step(full, nxt, [chunk_to(full, b, op.BASKETS[b]) for b in range(op.NUM_BASKETS)])
    assert flag(nxt, keys.FAILURE).all()
    z_fail = norm.normalize(nxt[keys.FINAL_STATE])
    distance = (norm.normalize(finals)[:, None] - z_fail[None]).square().sum(-1).numpy()  # [demos, baskets]
    same = modes[:, None] == np.arange(op.NUM_BASKETS)[None]
    assert (distance[same] < 0.3).all() and (distance[~same] > 0.3).all()


def test_predicted_final_state_is_where_the_physics_leaves_the_cube():
    """OP's model of the task (``predict_final_state``: the release point) against the settled physics: over a
    free basket, a full basket's stack and the bare table it names the same basket and lies within the shaft's
    play (a cube does not always drop straight down)."""
    env = op.ObjectPacking(batch_size=op.NUM_BASKETS + 1, seed=15)
    td = env.reset()
    fill(env, 1, (0, op.CAPACITY, 0))  # scene 1's basket 1 is full
    targets = [op.BASKETS[0] + (0.01, -0.008), op.BASKETS[1], op.BASKETS[2] + (-0.005, 0.01), (0.20, 0.25)]
    chunks = np.stack([chunk_to(env, i, xy) for i, xy in enumerate(targets)])
    predicted = op.ObjectPacking.predict_final_state(chunks)
    np.testing.assert_allclose(predicted, np.stack(targets))
    nxt = step(env, td, chunks)
    assert [env.last[i].verdict for i in range(4)] == ["packed", "above_rim", "packed", "off_basket"]
    final = nxt[keys.FINAL_STATE].numpy()
    np.testing.assert_array_equal(op.over_shaft(predicted), op.over_shaft(final))
    assert np.linalg.norm(predicted - final, axis=1).max() < op.INTERIOR_HALF
    assert op.ObjectPacking.chunk_features() == ("action", "learned", "final_state")
