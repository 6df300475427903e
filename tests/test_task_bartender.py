"""bartender (BT): the physics decides fill / overflow / miss; nearest-first demos; implicit objective; seeding."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import ccdp.tasks.bartender as bt
from ccdp import keys
from ccdp.tasks.demonstrator import ScriptedDemonstrator

CUPS = np.array([[0.30, -0.15], [0.40, 0.15], [0.50, -0.20], [0.58, 0.10]])  # nearest-first from (0, 0)


def place_cups(env, i, cups=CUPS):
    """Give scene ``i`` the cup layout ``cups`` (after a reset), empty."""
    env.scenarios[i] = {"cups": np.asarray(cups, dtype=float)}
    env.apply_scenario(i, env.scenarios[i])


def pour_plan(env, i, cup=None, aim=None, tilts=bt.DEMO_TILTS):
    """The demonstrator's 8 waypoints to pour at ``aim`` (default: just short of cup ``cup``'s centre), no jitter."""
    if aim is None:
        aim = env.models[i].body_pos[env.layout.cup_bodies[cup], :2] - bt.pour_offset()
    start = env.datas[i].qpos[env.layout.hand_qpos[:2]].copy()
    carry = start + (np.asarray(aim) - start) * (np.arange(1, 5)[:, None] / 4.0)
    return np.concatenate([np.c_[carry, np.zeros(4)], np.c_[np.repeat(np.asarray(aim)[None], 4, axis=0), tilts]])


def attempt(env, i, plan):
    """Execute one attempt (two chunks of 4) in scene ``i`` directly; return the Outcome of its end."""
    env.execute(i, plan[:4])
    mid = env.outcome(i)
    assert not mid.attempt_over and mid.implicit_ok is None
    env.execute(i, plan[4:])
    return env.outcome(i)


def step(env, td, chunks):
    td[keys.ACTION] = torch.as_tensor(np.asarray(chunks), dtype=torch.float32)
    return env.step(td)["next"]


def flag(td, key):
    return td[key].reshape(-1).numpy()


def test_mjcf_matches_the_module_constants():
    env = bt.Bartender(batch_size=1)
    model = env.models[0]
    assert model.body("hand").pos[2] == pytest.approx(bt.MOUTH_Z)
    for k in range(bt.NUM_CUPS):
        radius, half = model.geom(f"glass{k}").size[:2]
        assert radius == pytest.approx(bt.CUP_RADIUS) and 2 * half == pytest.approx(bt.RIM_Z)
        assert model.geom(f"liquid{k}").size[0] == pytest.approx(bt.OPENING_RADIUS)
    assert model.site("mouth").pos == pytest.approx(np.zeros(3))  # the tilt hinge passes through the mouth
    assert model.jnt_range[model.joint("tilt").id][1] >= bt.ACTION_HIGH[2]
    assert bt.Bartender.obs_dim == 3 + 2 * bt.NUM_CUPS and bt.Bartender.num_modes == bt.NUM_CUPS
    assert bt.Bartender.num_subgoals == bt.NUM_CUPS and bt.Bartender.memory_records == "subgoal"
    assert bt.Bartender.chunks_per_attempt * bt.Bartender.default_execute == bt.ATTEMPT_WAYPOINTS


@pytest.mark.parametrize("batch", [1, 8])
def test_specs(batch):
    env = bt.Bartender(batch_size=batch, seed=0)
    check_env_specs(env, seed=0)
    assert env.action_spec.shape[-2:] == (4, 3)
    assert env.observation_spec[keys.HISTORY].shape[-1] == 2 * (3 + env.obs_dim)


def test_a_pour_into_an_empty_cup_fills_it():
    """Every cup, from empty: the stream lands in it, one dose goes in, it is filled, nothing spills."""
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    place_cups(env, 0)
    for cup in range(bt.NUM_CUPS):
        out = attempt(env, 0, pour_plan(env, 0, cup))
        pour = env.last_pour[0]
        assert pour.verdict == "filled" and pour.filled == [cup]
        assert pour.delivered[cup] > 0.99 and pour.poured == pytest.approx(bt.DOSE) and pour.overflow == 0.0
        assert out.subgoal_reached and out.attempt_over and out.implicit_ok
        assert out.success == (cup == bt.NUM_CUPS - 1)  # success once all are filled
        np.testing.assert_allclose(out.final_state, CUPS[cup], atol=0.01)  # where the pour ended
        assert pour.max_tilt > 2.0  # the servo really tilted the bottle
    assert env.filled(0).all()


def test_a_pour_into_a_filled_cup_overflows_and_fails():
    env = bt.Bartender(batch_size=2, seed=0)
    td = env.reset()
    for i in range(2):
        place_cups(env, i)
    first = [pour_plan(env, i, cup=i) for i in range(2)]
    td = step(env, td, [p[:4] for p in first])
    td = step(env, td, [p[4:] for p in first])
    assert flag(td, keys.ATTEMPT).tolist() == [1, 1] and not flag(td, keys.SUCCESS).any()
    # the bottle is back at the serving position, refilled; the observation is the initial one
    np.testing.assert_allclose(td[keys.OBSERVATION].numpy()[:, :3], 0.0, atol=1e-9)
    again = [pour_plan(env, i, cup=i) for i in range(2)]
    env.execute(0, again[0][:4])
    env.execute(0, again[0][4:])
    out = env.outcome(0)
    pour = env.last_pour[0]
    assert pour.verdict == "overflow" and out.failure and not out.subgoal_reached
    assert out.implicit_ok is None  # a failed attempt does not count for the implicit objective
    assert pour.overflow == pytest.approx(1.0 + 1.0 - bt.CAPACITY, abs=0.02)  # 0.4 dose over the rim
    assert env.levels[0, 0] == pytest.approx(bt.CAPACITY)  # brim-full
    np.testing.assert_allclose(out.final_state, CUPS[0], atol=0.01)


def test_a_pour_that_misses_every_cup_fails_and_spills():
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    place_cups(env, 0)
    between = (CUPS[0] + CUPS[1]) / 2.0 - bt.pour_offset()  # the gap between two cups
    out = attempt(env, 0, pour_plan(env, 0, aim=between))
    pour = env.last_pour[0]
    assert pour.verdict == "miss" and out.failure and not out.subgoal_reached and out.implicit_ok is None
    assert pour.spilled > 0.99 and pour.delivered.sum() < 0.01
    np.testing.assert_array_equal(env.levels[0], np.zeros(bt.NUM_CUPS))
    np.testing.assert_allclose(out.final_state, between + bt.pour_offset(), atol=0.01)


def test_the_tilt_is_physical_a_shallow_tilt_pours_nothing_or_part():
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    place_cups(env, 0)
    # below the full bottle's pour angle: nothing comes out (dry), the cups stay empty
    out = attempt(env, 0, pour_plan(env, 0, cup=0, tilts=(0.6, 0.6, 0.6, 0.0)))
    assert env.last_pour[0].verdict == "dry" and out.failure and env.last_pour[0].poured == 0.0
    # a tilt just past it pours only part of the dose: too little to fill the cup (a failure, not a fill)
    out = attempt(env, 0, pour_plan(env, 0, cup=0, tilts=(1.1, 1.1, 1.1, 0.0)))
    pour = env.last_pour[0]
    assert pour.verdict == "miss" and out.failure and 0.1 < pour.delivered[0] < bt.FILL_LEVEL
    assert 1.0 < pour.max_tilt < 1.15
    # the servo lags its set point: one 0.2 s waypoint from upright toward 1.2 rad does not get there
    env.begin_attempt(0)
    env.execute(0, np.array([[0.0, 0.0, 1.2]]))
    assert 0.8 < env.datas[0].qpos[env.layout.hand_qpos[2]] < 1.2


def test_demonstrations_fill_nearest_first_and_always_succeed():
    B = 16
    env = bt.Bartender(batch_size=B, seed=3, split="demo")
    td = env.reset()
    demo = ScriptedDemonstrator(env)
    modes, verdicts = [], []
    for s in range(2 * bt.NUM_CUPS):
        td = demo(td)
        modes.append(td[keys.MODE].numpy().copy())
        td = env.step(td)["next"]
        if s % 2 == 1:
            verdicts.append([p.verdict for p in env.last_pour])
            assert all(p.overflow == 0.0 and p.spilled < 0.02 for p in env.last_pour)
        ends = s % 2 == 1  # the second chunk ends the attempt: a sub-goal, and the implicit objective judges it
        assert (flag(td, keys.SUBGOAL_REACHED) == ends).all() and (flag(td, keys.IMPLICIT_COUNTS) == ends).all()
        assert (flag(td, keys.SUBGOALS) == (s + 1) // 2).all()
        if s < 2 * bt.NUM_CUPS - 1:
            assert not flag(td, keys.SUCCESS).any() and not flag(td, "done").any()
    np.testing.assert_array_equal(np.stack(modes[::2]), np.repeat(np.arange(bt.NUM_CUPS)[:, None], B, axis=1))
    np.testing.assert_array_equal(np.stack(modes[1::2]), np.stack(modes[::2]))  # one cup per attempt
    assert all(v == "filled" for row in verdicts for v in row)
    assert flag(td, "terminated").all() and (flag(td, keys.ATTEMPT) == bt.NUM_CUPS).all()
    assert flag(td, keys.IMPLICIT_OK).all()


def test_implicit_objective_on_hand_made_orders():
    """Only fills count; a fill respects the objective iff it chose the nearest cup still unfilled."""
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    place_cups(env, 0)
    results = []
    for cup in (1, 0, 0, 3, 2):  # skip, nearest, repeat (overflow), skip, nearest
        out = attempt(env, 0, pour_plan(env, 0, cup))
        results.append((env.last_pour[0].verdict, out.implicit_ok))
    assert results == [("filled", False), ("filled", True), ("overflow", None), ("filled", False), ("filled", True)]
    assert env.filled(0).all()


def test_dp_model_of_the_budget_calibration():
    """The docstring's DP model, run in the physics: 32 scenes, one per pattern of 5 coin flips after the first pour.

    Flip 1: pour into the cup after the one poured into last (reading the history); 0: into the nearest cup.
    It fills in nearest-first order only, and succeeds within the budget in 8 of the 32 patterns (0.25).
    """
    patterns = (np.arange(32)[:, None] >> np.arange(5)) & 1
    env = bt.Bartender(batch_size=32, seed=5)
    td = env.reset()
    start_obs = td[keys.OBSERVATION].clone()
    last = np.zeros(32, dtype=int)
    succeeded = np.zeros(32, dtype=bool)
    implicit = np.ones(32, dtype=bool)
    for a in range(env.max_attempts):
        cups = np.zeros(32, dtype=int) if a == 0 else np.where(patterns[:, a - 1] == 1, np.minimum(last + 1, 3), 0)
        plans = [pour_plan(env, i, cup=int(c)) for i, c in enumerate(cups)]
        td = step(env, td, [p[:4] for p in plans])
        td = step(env, td, [p[4:] for p in plans])
        for i in np.flatnonzero(~succeeded):
            pour = env.last_pour[i]
            assert pour.verdict == ("filled" if pour.levels_before[cups[i]] < bt.FILL_LEVEL else "overflow")
            if pour.verdict == "filled":
                implicit[i] &= pour.filled == [int(np.flatnonzero(pour.levels_before < bt.FILL_LEVEL)[0])]
        succeeded |= flag(td, keys.SUCCESS)
        last = cups
        if a < env.max_attempts - 1:  # every attempt starts from the initial observation
            torch.testing.assert_close(td[keys.OBSERVATION][~succeeded], start_obs[~succeeded])
    assert succeeded.sum() == 8 and implicit.all()
    runs_of_3 = patterns[:, :3].all(1) | patterns[:, 1:4].all(1) | patterns[:, 2:].all(1)
    np.testing.assert_array_equal(succeeded, runs_of_3)
    assert (flag(td, "truncated")[~succeeded]).all()


def test_seeded_scenarios_repeat_and_do_not_depend_on_the_batch_size():
    def scenarios(seed, batch, resets=2):
        env = bt.Bartender(batch_size=batch, seed=seed)
        for _ in range(resets):
            env.reset()
        return env.scenario_log

    a, b, c = scenarios(7, 3), scenarios(7, 3), scenarios(8, 3)
    assert sorted(a) == list(range(6))
    for e in a:
        np.testing.assert_array_equal(a[e]["cups"], b[e]["cups"])
    assert not np.allclose(a[0]["cups"], c[0]["cups"])
    small = scenarios(7, 2, resets=3)  # episodes 0..5 again, drawn 2 at a time
    for e in range(6):
        np.testing.assert_array_equal(a[e]["cups"], small[e]["cups"])
    cups = np.stack([s["cups"] for s in a.values()])
    dist = np.linalg.norm(cups, axis=-1)
    assert (np.diff(dist, axis=1) >= bt.MIN_RANK_GAP).all()  # nearest-first, clearly ordered
    assert (cups >= bt.CUP_AREA_LOW).all() and (cups <= bt.CUP_AREA_HIGH).all()
