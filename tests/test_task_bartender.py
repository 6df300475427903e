"""bartender (BT): the physics decides fill / overflow / miss / dry; nearest-first demos; implicit objective; seeding."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import ccdp.tasks.bartender as bt
from ccdp import keys
from ccdp.tasks.demonstrator import ScriptedDemonstrator

CUPS = np.array([[0.30, -0.15], [0.40, 0.12], [0.50, -0.20], [0.60, 0.08]])  # nearest-first from (0, 0)


def place_cups(env, i, cups=CUPS):
    """Give scene ``i`` the cup layout ``cups`` (after a reset), empty."""
    env.scenarios[i] = {"cups": np.asarray(cups, dtype=float)}
    env.apply_scenario(i, env.scenarios[i])


def plan(cup=None, aim=None, tilts=bt.DEMO_TILTS):
    """The demonstrator's 4 waypoints, without jitter, pouring at ``aim`` (default: just short of cup ``cup``)."""
    return bt.pour_waypoints(CUPS[cup] - bt.pour_offset() if aim is None else aim, tilts)


def pour(env, i, waypoints):
    """One attempt in scene ``i`` executed directly; its Outcome (the bottle then goes back for a refill)."""
    env.execute(i, waypoints)
    out = env.outcome(i)
    env.begin_attempt(i)
    return out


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
    assert bt.Bartender.chunks_per_attempt == 1 and bt.Bartender.default_execute == bt.ATTEMPT_WAYPOINTS
    with pytest.raises(ValueError, match="execute"):
        bt.Bartender(batch_size=1, execute=2)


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
        out = pour(env, 0, plan(cup))
        p = env.last_pour[0]
        assert p.verdict == "filled" and p.filled == [cup]
        assert p.delivered[cup] > 0.99 and p.poured == pytest.approx(bt.DOSE) and p.overflow == 0.0
        assert out.subgoal_reached and out.attempt_over and out.implicit_ok and not out.failure
        assert out.success == (cup == bt.NUM_CUPS - 1)  # success once all are filled
        np.testing.assert_allclose(out.final_state, CUPS[cup], atol=0.005)  # where the pour ended
        assert p.max_tilt > 2.0  # the servo really tilted the bottle
    assert env.filled(0).all()


def test_the_stream_must_land_inside_the_opening():
    """2 cm off the aim still fills; 4.5 cm off (beyond the 3.9 cm opening) most of the dose lands on the table."""
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    for off, verdict in ((0.02, "filled"), (0.045, "miss")):
        for direction in ([1, 0], [0, 1], [-1, 0]):
            place_cups(env, 0)
            out = pour(env, 0, plan(aim=CUPS[1] - bt.pour_offset() + off * np.array(direction)))
            assert env.last_pour[0].verdict == verdict, (off, direction)
            assert out.failure == (verdict == "miss")


def test_a_pour_into_a_filled_cup_overflows_and_fails():
    env = bt.Bartender(batch_size=2, seed=0)
    td = env.reset()
    for i in range(2):
        place_cups(env, i)
    td = step(env, td, [plan(cup=i) for i in range(2)])
    assert flag(td, keys.ATTEMPT).tolist() == [1, 1] and flag(td, keys.SUBGOAL_REACHED).all()
    # the bottle is back at the serving position, refilled; the observation is the initial one
    np.testing.assert_allclose(td[keys.OBSERVATION].numpy()[:, :3], 0.0, atol=1e-9)
    assert env.bottle.tolist() == [bt.DOSE, bt.DOSE]
    td = step(env, td, [plan(cup=0), plan(cup=0)])  # scene 0 pours into its filled cup again
    p = env.last_pour[0]
    assert p.verdict == "overflow" and flag(td, keys.FAILURE).tolist() == [True, False]
    assert not flag(td, keys.IMPLICIT_COUNTS)[0]  # a failed attempt does not count for the implicit objective
    assert p.overflow == pytest.approx(1.0 + 1.0 - bt.CAPACITY, abs=0.02)  # 0.4 dose over the rim
    assert env.levels[0, 0] == pytest.approx(bt.CAPACITY)  # brim-full
    np.testing.assert_allclose(td[keys.FINAL_STATE][0].numpy(), CUPS[0], atol=0.005)
    assert env.last_pour[1].verdict == "filled" and env.last_pour[1].filled == [0]


def test_a_pour_that_misses_every_cup_fails_and_spills():
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    place_cups(env, 0)
    between = (CUPS[0] + CUPS[1]) / 2.0 - bt.pour_offset()  # the gap between two cups
    out = pour(env, 0, plan(aim=between))
    p = env.last_pour[0]
    assert p.verdict == "miss" and out.failure and not out.subgoal_reached and out.implicit_ok is None
    assert p.spilled > 0.99 and p.delivered.sum() < 0.01
    np.testing.assert_array_equal(env.levels[0], np.zeros(bt.NUM_CUPS))
    np.testing.assert_allclose(out.final_state, between + bt.pour_offset(), atol=0.005)
    assert env.models[0].geom_size[env.layout.puddle_geom, 0] > 0.04  # the puddle shows it


def test_the_tilt_is_physical_a_shallow_tilt_pours_nothing_or_part():
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    place_cups(env, 0)
    # below the full bottle's pour angle: nothing comes out (dry), the cups stay empty
    out = pour(env, 0, plan(cup=0, tilts=(0.0, 0.6, 0.6, 0.0)))
    assert env.last_pour[0].verdict == "dry" and out.failure and env.last_pour[0].poured == 0.0
    # a tilt past it pours only part of the dose (the pour angle rises as the bottle empties): too little
    out = pour(env, 0, plan(cup=0, tilts=(0.0, 1.3, 1.3, 0.0)))
    p = env.last_pour[0]
    assert p.verdict == "miss" and out.failure and 0.1 < p.delivered[0] < bt.FILL_LEVEL
    assert 1.25 < p.max_tilt < 1.35
    # the servo lags its set point: 40 ms after a step command from upright to 1.2 rad the bottle is not there
    env.datas[0].ctrl[2] = 1.2
    env.physics_step(0, 10)
    assert 0.2 < env.datas[0].qpos[env.layout.hand_qpos[2]] < 1.0


def test_demonstrations_fill_nearest_first_and_always_succeed():
    """Mode frequencies: the k-th pour of every demonstration goes into the k-th nearest cup (100 %), and the
    predicted chunk's second pour into the next one."""
    B = 16
    env = bt.Bartender(batch_size=B, seed=3, split="demo")
    td = env.reset()
    demo = ScriptedDemonstrator(env)
    modes = []
    for k in range(bt.NUM_CUPS):
        td = demo(td)
        modes.append(td[keys.MODE].numpy().copy())
        chunk = td[keys.ACTION_CHUNK].numpy()
        cups = np.stack([env.cups(i) for i in range(B)])
        for half, cup in ((slice(0, 4), k), (slice(4, 8), min(k + 1, bt.NUM_CUPS - 1))):
            aim = cups[:, cup] - bt.pour_offset()
            assert (np.linalg.norm(chunk[:, half, :2] - aim[:, None], axis=-1) <= bt.DEMO_JITTER + 1e-9).all()
        td = env.step(td)["next"]
        assert all(p.verdict == "filled" and p.filled == [k] and p.spilled < 0.02 for p in env.last_pour)
        assert flag(td, keys.SUBGOAL_REACHED).all() and flag(td, keys.IMPLICIT_COUNTS).all()
        assert (flag(td, keys.SUBGOALS) == k + 1).all()
        assert flag(td, keys.SUCCESS).all() == (k == bt.NUM_CUPS - 1) and flag(td, "done").all() == (k == 3)
    np.testing.assert_array_equal(np.stack(modes), np.repeat(np.arange(bt.NUM_CUPS)[:, None], B, axis=1))
    assert flag(td, "terminated").all() and (flag(td, keys.ATTEMPT) == bt.NUM_CUPS).all()
    assert flag(td, keys.IMPLICIT_OK).all()


def test_the_history_shows_the_last_pour_and_nothing_older():
    """Every decision sees the same observation (bottle at the tap); h_t holds the last pour's final 2 waypoints."""
    env = bt.Bartender(batch_size=1, seed=0)
    td = env.reset()
    place_cups(env, 0)
    start = env.observe(0)
    for cup in (2, 1):
        td = step(env, td, [plan(cup)])
        np.testing.assert_allclose(td[keys.OBSERVATION][0].numpy(), start, atol=1e-9)
        h = td[keys.HISTORY][0].numpy()
        actions, states = h[:2 * 3].reshape(2, 3), h[2 * 3:].reshape(2, -1)
        np.testing.assert_allclose(actions, plan(cup)[2:], atol=1e-6)  # hold and upright at cup's pour point
        np.testing.assert_allclose(states[:, :2], np.repeat((CUPS[cup] - bt.pour_offset())[None], 2, 0), atol=0.01)


def test_implicit_objective_on_hand_made_orders():
    """Only fills count; a fill respects the objective iff it chose the nearest cup still unfilled."""
    env = bt.Bartender(batch_size=1, seed=0)
    env.reset()
    place_cups(env, 0)
    results = []
    for cup in (1, 0, 0, 3, 2):  # skip, nearest, repeat (overflow), skip, nearest
        out = pour(env, 0, plan(cup))
        results.append((env.last_pour[0].verdict, out.implicit_ok))
    assert results == [("filled", False), ("filled", True), ("overflow", None), ("filled", False), ("filled", True)]
    assert env.filled(0).all()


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
    assert (np.linalg.norm(cups - np.asarray(bt.CUP_SLOTS), axis=-1) <= bt.SLOT_JITTER).all()
    gaps = np.linalg.norm(cups[:, :, None] - cups[:, None], axis=-1)[:, *np.triu_indices(bt.NUM_CUPS, 1)]
    assert (gaps >= bt.MIN_CUP_GAP).all()
