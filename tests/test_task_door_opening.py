"""door_opening (DO): physics-based success / failure for every hidden mechanism, the demonstrator, seeding, budget."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from ccdp import keys
from ccdp.tasks import door_opening as do
from ccdp.tasks.demonstrator import ScriptedDemonstrator

NUM = len(do.MECHANISMS)


def force_mechanisms(env, mechanisms):
    """Give scene i the hidden mechanism ``mechanisms[i]`` (after a reset)."""
    for i, mechanism in enumerate(mechanisms):
        env.scenarios[i] = {"mechanism": int(mechanism)}
        env.apply_scenario(i, env.scenarios[i])


def demo_for(env, i, mechanism):
    """The demonstrator's chunk for ``mechanism`` in scene i (whatever the scene's true mechanism)."""
    true = env.scenarios[i]
    env.scenarios[i] = {"mechanism": mechanism}
    chunk = env.demonstrate(i, env.predict_len).chunk
    env.scenarios[i] = true
    return chunk


def step(env, td, chunks):
    td[keys.ACTION] = torch.as_tensor(np.asarray(chunks), dtype=torch.float32)
    return env.step(td)["next"]


def flag(td, key):
    return td[key].reshape(-1).numpy()


@pytest.mark.parametrize("batch", [1, 8])
def test_specs(batch):
    env = do.DoorOpening(batch_size=batch, seed=0)
    check_env_specs(env, seed=0)
    assert env.action_spec.shape[-2:] == (8, 3) and env.observation_spec[keys.HISTORY].shape[-1] == 2 * (3 + 6)


def test_each_mechanism_opens_only_with_its_own_motion():
    """Scene k hides mechanism k; the demo motion of mechanism a opens it iff a == k, else the handle barely moves."""
    env = do.DoorOpening(batch_size=NUM, seed=1)
    for action_mechanism in range(NUM):
        td = env.reset()
        force_mechanisms(env, range(NUM))
        nxt = step(env, td, [demo_for(env, i, action_mechanism) for i in range(NUM)])
        opens = np.arange(NUM) == action_mechanism
        np.testing.assert_array_equal(flag(nxt, keys.SUCCESS), opens)
        np.testing.assert_array_equal(flag(nxt, keys.FAILURE), ~opens)
        moved = np.linalg.norm(nxt[keys.FINAL_STATE].numpy(), axis=1)
        assert moved[opens].min() > do.OPENED_TRAVEL and moved[~opens].max() < do.MOVED_DISPLACEMENT, (action_mechanism, moved)
        assert [env.verdicts[i] for i in range(NUM)] == ["opened" if o else "stuck" for o in opens]
        np.testing.assert_array_equal(flag(nxt, keys.ATTEMPT), 1)


def test_demonstrator_always_opens_at_first_attempt():
    env = do.DoorOpening(batch_size=48, seed=2)
    start = env.reset()
    mechanisms = np.array([s["mechanism"] for s in env.scenarios])  # (the rollout resets done scenes at its end)
    assert set(mechanisms) == set(range(NUM))
    rollout = env.rollout(1, ScriptedDemonstrator(env), tensordict=start, auto_reset=False, break_when_any_done=False)
    np.testing.assert_array_equal(rollout[keys.MODE][:, 0].numpy(), mechanisms)
    assert rollout["next", keys.SUCCESS].all() and not rollout["next", keys.FAILURE].any()
    np.testing.assert_array_equal(rollout["next", keys.ATTEMPT].numpy(), 1)
    moved = np.linalg.norm(rollout["next", keys.FINAL_STATE][:, 0].numpy(), axis=1)
    assert moved.min() > do.OPENED_TRAVEL + 0.02, moved.min()
    final = rollout[keys.ACTION][:, 0, -1].numpy()  # the demo's last waypoint, per scene
    along = np.einsum("bd,bd->b", final, do.OPEN_DIRECTIONS[mechanisms])
    assert 0.19 < along.min() and along.max() < 0.25
    assert np.abs(final - along[:, None] * do.OPEN_DIRECTIONS[mechanisms]).max() <= do.DEMO_DRIFT * np.sqrt(2)


def test_no_motion_fails_and_the_hand_stays_at_the_handle():
    env = do.DoorOpening(batch_size=2, seed=3)
    nxt = step(env, env.reset(), np.zeros((2, 8, 3)))
    assert flag(nxt, keys.FAILURE).all() and not flag(nxt, keys.SUCCESS).any()
    assert env.verdicts == ["stuck", "stuck"]
    np.testing.assert_allclose(nxt[keys.OBSERVATION].numpy(), 0.0, atol=1e-6)


def test_partial_opening_is_a_failure():
    env = do.DoorOpening(batch_size=NUM, seed=4)
    td = env.reset()
    force_mechanisms(env, range(NUM))
    short = [0.4 * demo_for(env, i, i) for i in range(NUM)]  # the right motion, 40 % of the way
    nxt = step(env, td, short)
    assert flag(nxt, keys.FAILURE).all() and not flag(nxt, keys.SUCCESS).any()
    moved = np.linalg.norm(nxt[keys.FINAL_STATE].numpy(), axis=1)
    assert (moved > do.MOVED_DISPLACEMENT).all() and (moved < do.OPENED_TRAVEL).all(), moved
    assert env.verdicts == ["partial"] * NUM


def test_failure_regrasps_counts_attempts_and_truncates_at_the_budget():
    env = do.DoorOpening(batch_size=NUM, seed=5)
    td = env.reset()
    force_mechanisms(env, range(NUM))
    wrong = [demo_for(env, i, (i + 1) % NUM) for i in range(NUM)]
    for attempt in range(1, env.max_attempts + 1):
        td = step(env, td, wrong)
        assert flag(td, keys.FAILURE).all()
        np.testing.assert_array_equal(flag(td, keys.ATTEMPT), attempt)
        if attempt < env.max_attempts:  # the hand is back at the shut handle, grasping it again
            np.testing.assert_allclose(td[keys.OBSERVATION].numpy(), 0.0, atol=1e-9)
            assert all(env.datas[i].eq_active[0] for i in range(NUM))
        np.testing.assert_array_equal(flag(td, "truncated"), attempt == env.max_attempts)
        np.testing.assert_array_equal(flag(td, "done"), attempt == env.max_attempts)
    # the history holds the last H = 2 waypoints of the wrong chunk and the states they reached
    history = td[keys.HISTORY].numpy().reshape(NUM, -1)
    np.testing.assert_allclose(history[:, : 2 * 3].reshape(NUM, 2, 3), np.stack(wrong)[:, -2:], atol=1e-6)


def test_systematic_search_opens_every_door_within_four_attempts():
    """Trying lift, pull, slide_left, slide_right in turn: a failed attempt leaves the scene openable."""
    env = do.DoorOpening(batch_size=8, seed=6)
    td = env.reset()
    mechanisms = np.array([s["mechanism"] for s in env.scenarios])
    first_success = np.full(8, -1)
    for attempt in range(NUM):
        td = step(env, td, [demo_for(env, i, attempt) for i in range(8)])
        first_success[(first_success < 0) & flag(td, keys.SUCCESS)] = attempt
    np.testing.assert_array_equal(first_success, mechanisms)


def test_locked_door_does_not_explode():
    """Full-force pulls (the action bound, every corner of the action box) against locked joints stay calm."""
    env = do.DoorOpening(batch_size=NUM, seed=7)
    env.reset()
    force_mechanisms(env, range(NUM))
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T * do.ACTION_BOUND
    axes = np.concatenate([np.eye(3), -np.eye(3)]) * do.ACTION_BOUND
    for i in range(NUM):
        free = do.OPEN_DIRECTIONS[i]
        for target in np.concatenate([corners, axes]):
            if target @ free > 0:
                continue  # that pull has a component along the free direction
            env.apply_scenario(i, env.scenarios[i])
            env.execute(i, np.repeat(target[None], 8, axis=0))
            data = env.datas[i]
            assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
            assert np.linalg.norm(env.handle_displacement(i)) < 0.01, (i, target)
            assert not env.outcome(i).success


def test_seeded_draws_repeat():
    def draw(seed):
        env = do.DoorOpening(batch_size=16, seed=seed)
        td = env.reset()
        rng = np.random.default_rng(0)
        nxt = step(env, td, rng.uniform(-do.ACTION_BOUND, do.ACTION_BOUND, size=(16, 8, 3)))
        return [s["mechanism"] for s in env.scenarios], nxt[keys.FINAL_STATE].numpy()

    mechanisms, final = draw(11)
    again, final_again = draw(11)
    other, _ = draw(12)
    assert mechanisms == again and mechanisms != other
    np.testing.assert_array_equal(final, final_again)
