"""object_manipulation (OM): grip limits decide which primitive moves which mass; demos, classifier, seeding."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from ccdp import keys
from ccdp.tasks import object_manipulation as om
from ccdp.tasks.base import mujoco, scenario_seed
from ccdp.tasks.demonstrator import ScriptedDemonstrator

N = len(om.PRIMITIVES)
LIGHT, MEDIUM, HEAVY = range(3)
FEASIBLE = np.array([[1, 1, 1], [0, 1, 1], [0, 0, 1]], dtype=bool)  # [mass class, primitive]
HANDS = {om.ONE_ARM: 1, om.TWO_ARM: 2, om.PUSH: 0}  # hands that hold the cube while a primitive runs


def force_masses(env, classes, scale=1.0):
    """Give scene i the mass class ``classes[i]`` at its nominal mass × ``scale`` (after a reset)."""
    for i, k in enumerate(classes):
        env.scenarios[i] = {"mass_class": int(k), "mass": om.NOMINAL_MASS[int(k)] * scale}
        env.apply_scenario(i, env.scenarios[i])


def step(env, td, chunks):
    td[keys.ACTION] = torch.as_tensor(np.asarray(chunks), dtype=torch.float32)
    return env.step(td)["next"]


def attempt(env, td, plans):
    """One attempt of the 8-waypoint ``plans`` [B, 8, 8] as two env steps (p = 4); returns both "next" tds."""
    mid = step(env, td, plans[:, :4])
    return mid, step(env, mid.clone(), plans[:, 4:])


def flag(td, key):
    return td[key].reshape(-1).numpy()


@pytest.fixture(scope="module")
def grid():
    """Every primitive (the demonstrator's plan) on every mass class: scene 3k + a is class k, primitive a."""
    env = om.ObjectManipulation(batch_size=N * N, seed=0)
    td = env.reset()
    force_masses(env, np.repeat(np.arange(N), N))
    plans = np.stack([env.plan(i, i % N) for i in range(N * N)])
    mid, end = attempt(env, td, plans)
    return env, plans, mid, end


def test_mjcf_matches_the_module_constants():
    env = om.ObjectManipulation(batch_size=1)
    model = env.models[0]
    assert model.geom("object").size == pytest.approx([om.HALF] * 3)
    assert model.geom("right_palm").size == pytest.approx([om.PALM_HALF] * 3)
    assert model.geom("object").friction[0] == pytest.approx(om.FRICTION)
    assert model.body("object").pos == pytest.approx([*om.START, om.REST_Z])
    assert model.geom("goal_pad").pos[:2] == pytest.approx(om.GOAL)
    assert model.actuator_gainprm[:, 0] == pytest.approx([om.SERVO_KP] * 6)
    assert model.actuator_forcerange[:, 1] == pytest.approx([40.0] * 6)
    assert model.opt.timestep * om.SEGMENT_STEPS == pytest.approx(0.4)
    # the mass ladder the docstring promises: one grip < medium weight < two grips < heavy weight, push friction < 40 N
    g = 9.81
    low, high = 1.0 - om.MASS_JITTER, 1.0 + om.MASS_JITTER
    light, medium, heavy = (np.array(om.NOMINAL_MASS) * g)
    assert light * high < om.GRIP_LIMIT < medium * low and medium * high < 2 * om.GRIP_LIMIT < heavy * low
    assert om.FRICTION * heavy * high < 40.0


def test_each_primitive_moves_exactly_the_masses_it_can(grid):
    """One arm lifts light only, two arms light and medium, pushing moves all three; failures are 'not_lifted'."""
    env, _, mid, end = grid
    success = flag(end, keys.SUCCESS).reshape(N, N)
    np.testing.assert_array_equal(success, FEASIBLE)
    np.testing.assert_array_equal(flag(end, keys.FAILURE).reshape(N, N), ~FEASIBLE)
    assert not flag(mid, keys.SUCCESS).any() and not flag(mid, keys.FAILURE).any()  # mid-attempt: nothing over yet
    np.testing.assert_array_equal(flag(mid, keys.ATTEMPT), 0)
    np.testing.assert_array_equal(flag(end, keys.ATTEMPT), 1)
    verdicts = np.array(env.verdicts).reshape(N, N)
    assert (verdicts[FEASIBLE] == "placed").all() and (verdicts[~FEASIBLE] == "not_lifted").all(), verdicts
    final = end[keys.FINAL_STATE].numpy()
    placed = np.linalg.norm(final[:, :2] - om.GOAL, axis=1).reshape(N, N)
    assert placed[FEASIBLE].max() < om.GOAL_RADIUS - 0.01, placed
    stayed = np.linalg.norm(final[:, :2] - om.START, axis=1).reshape(N, N)
    assert stayed[~FEASIBLE].max() < om.MOVED, stayed  # the slipped grips left the cube on the start pad
    np.testing.assert_allclose(final[:, 2], om.REST_Z, atol=2e-3)


def test_the_grip_limit_is_the_reason(grid):
    """Loads read from the welds: failed lifts hit the limit while the cube still rested; the lifts stayed clear."""
    env, _, _, _ = grid
    load = np.array([r.peak_load for r in env.reports]).reshape(N, N)
    limit = np.array([r.load_limit for r in env.reports]).reshape(N, N)
    picks = FEASIBLE[:, :2]
    np.testing.assert_array_equal(limit[:, :2], [[8, 16]] * 3)
    assert (load[:, :2][picks] / limit[:, :2][picks]).max() < 0.8, load  # ≥ 20 % margin under the limit
    assert (load[:, :2][~picks] > limit[:, :2][~picks]).all()
    np.testing.assert_array_equal(limit[:, 2], 0.0)  # the pushes held nothing
    rise = np.array([r.peak_rise for r in env.reports]).reshape(N, N)
    assert (rise[:, :2][picks] > 0.04).all() and (rise[:, :2][~picks] < om.LIFTED).all()
    assert (rise[:, 2] < om.LIFTED).all()  # a push slides the cube


def test_a_stronger_grip_would_lift_the_medium_cube_with_one_arm(monkeypatch):
    monkeypatch.setattr(om.scene, "GRIP_LIMIT", 14.0)  # the physics reads it there
    env = om.ObjectManipulation(batch_size=1, seed=0)
    td = env.reset()
    force_masses(env, [MEDIUM])
    _, end = attempt(env, td, env.plan(0, om.ONE_ARM)[None])
    assert flag(end, keys.SUCCESS).all() and env.verdicts == ["placed"]


@pytest.mark.parametrize("scale", [1.0 - om.MASS_JITTER, 1.0 + om.MASS_JITTER])
def test_the_ladder_holds_at_the_ends_of_the_mass_jitter(scale):
    env = om.ObjectManipulation(batch_size=N * N, seed=1)
    td = env.reset()
    force_masses(env, np.repeat(np.arange(N), N), scale=scale)
    _, end = attempt(env, td, np.stack([env.plan(i, i % N) for i in range(N * N)]))
    np.testing.assert_array_equal(flag(end, keys.SUCCESS).reshape(N, N), FEASIBLE)


def test_the_load_is_read_from_the_weld_rows():
    """Two hands hold the medium cube still after the lift: the welds lead the constraint arrays, carry its weight."""
    env = om.ObjectManipulation(batch_size=1, seed=2)
    env.reset()
    force_masses(env, [MEDIUM])
    env.execute(0, env.plan(0, om.TWO_ARM)[:4])  # pre-grasp, grasp pose, close, lift
    env._track(0, np.tile(env._target[0], (25, 1)), np.array([True, True]))  # hold still 0.4 s
    data, lay = env.datas[0], env.layout
    assert env.held(0).all() and env.object_position(0)[2] > om.REST_Z + 0.04
    equality = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    np.testing.assert_array_equal(data.efc_type[:12], equality)
    np.testing.assert_array_equal(data.efc_id[:12], [lay.welds[0]] * 6 + [lay.welds[1]] * 6)
    weight = env.scenarios[0]["mass"] * 9.81
    total = data.efc_force[0:3] + data.efc_force[6:9]
    assert np.linalg.norm(total) == pytest.approx(weight, rel=0.03)
    assert env._load[0] == pytest.approx(weight, rel=0.05)


def test_primitive_labels_and_the_implicit_objective(grid):
    """Hand-made cases: an attempt respects the order iff its primitive is no costlier than the cheapest feasible."""
    env, plans, mid, end = grid
    np.testing.assert_array_equal(end[keys.PRIMITIVE].argmax(-1).numpy(), np.tile(np.arange(N), N))
    assert end[keys.PRIMITIVE].sum(-1).eq(1).all() and mid[keys.PRIMITIVE].eq(0).all()  # no label mid-attempt
    ok = flag(end, keys.IMPLICIT_OK).reshape(N, N)
    np.testing.assert_array_equal(ok, [[True, False, False], [True, True, False], [True, True, True]])
    for i in range(N * N):
        assert env.classify_primitive(plans[i]) == i % N
    probe = om.ObjectManipulation(batch_size=1, seed=0)  # mid-attempt the objective does not count
    probe.reset()
    force_masses(probe, [LIGHT])
    probe.execute(0, plans[2, :4])
    result = probe.outcome(0)
    assert not result.attempt_over and result.implicit_ok is None and result.primitive is None


def test_the_physics_agrees_with_the_classifier(grid):
    """One arm: one hand held the cube; two arms: two; push: none, and the cube moved all the same."""
    env, _, _, end = grid
    labels = np.tile(np.arange(N), N)
    np.testing.assert_array_equal([r.hands_held for r in env.reports], [HANDS[a] for a in labels])
    moved = np.linalg.norm(end[keys.FINAL_STATE].numpy()[:, :2] - om.START, axis=1)
    assert (moved[labels == om.PUSH] > 0.2).all()


def test_classifier_is_vectorized_and_robust_to_perturbations():
    """On demonstrator chunks (first and second chunk of the attempt) and on perturbed ones, executed in the physics."""
    env = om.ObjectManipulation(batch_size=9, seed=3)
    td = env.reset()
    force_masses(env, [LIGHT] * 9)
    rng = np.random.default_rng(0)
    plans = np.stack([env.plan(i, i % N) for i in range(9)])
    labels = np.arange(9) % N
    np.testing.assert_array_equal(om.ObjectManipulation.classify_primitive(plans), labels)
    np.testing.assert_array_equal(om.ObjectManipulation.classify_primitive(plans[:, 4:]), labels)  # mid-attempt chunks
    perturbed = plans.copy()
    perturbed[..., om.POSITION_COLUMNS] += rng.uniform(-0.002, 0.002, size=(9, 8, 6))
    grip = perturbed[..., om.GRIP_COLUMNS]
    closed, opened = rng.uniform(0.6, 1.0, grip.shape), rng.uniform(0.0, 0.4, grip.shape)
    perturbed[..., om.GRIP_COLUMNS] = np.where(grip > 0.5, closed, opened)
    np.testing.assert_array_equal(om.ObjectManipulation.classify_primitive(perturbed), labels)
    assert [om.ObjectManipulation.classify_primitive(c) for c in perturbed] == list(labels)
    _, end = attempt(env, td, perturbed)
    np.testing.assert_array_equal(end[keys.PRIMITIVE].argmax(-1).numpy(), labels)
    np.testing.assert_array_equal([r.hands_held for r in env.reports], [HANDS[a] for a in labels])
    assert flag(end, keys.SUCCESS).all()  # a light cube yields to every primitive


def test_demonstrator_uses_the_primitives_70_20_10_and_the_test_masses_are_10_15_75():
    """Binomial bounds (4 sigma) over 2000 episodes of each split's stream, drawn as a reset draws them."""
    n = 2000
    env = om.ObjectManipulation(batch_size=1, seed=5)
    counts = {}
    for split in ("demo", "test"):
        env.split = split
        modes, classes = np.zeros(n, dtype=int), np.zeros(n, dtype=int)
        for e in range(n):
            env.rngs[0] = np.random.default_rng(scenario_seed(env.name, split, 5, e))
            env.scenarios[0] = env.sample_scenario(env.rngs[0])
            env.begin_attempt(0)
            modes[e], classes[e] = env.demonstrate(0, 8).mode, env.scenarios[0]["mass_class"]
        np.testing.assert_array_equal(modes, np.array(om.CHEAPEST_FEASIBLE)[classes])
        counts[split] = np.bincount(modes, minlength=N) / n
    for split, probs in (("demo", om.DEMO_CLASS_PROBS), ("test", om.TEST_CLASS_PROBS)):
        bound = 4 * np.sqrt(np.array(probs) * (1 - np.array(probs)) / n)
        assert (np.abs(counts[split] - probs) <= bound).all(), (split, counts[split])
    # and the env's own resets draw the same stream
    fresh = om.ObjectManipulation(batch_size=4, seed=5, split="test")
    fresh.reset()
    env.split = "test"
    drawn = [env.sample_scenario(np.random.default_rng(scenario_seed(env.name, "test", 5, e))) for e in range(4)]
    assert fresh.scenarios == drawn


def test_demonstrations_always_succeed_at_the_first_attempt():
    env = om.ObjectManipulation(batch_size=24, seed=6, split="demo")
    start = env.reset()
    classes = np.array([s["mass_class"] for s in env.scenarios])
    assert set(classes) == {LIGHT, MEDIUM, HEAVY}
    rollout = env.rollout(2, ScriptedDemonstrator(env), tensordict=start, auto_reset=False, break_when_any_done=False)
    success = rollout["next", keys.SUCCESS].reshape(24, 2).numpy()
    assert not success[:, 0].any() and success[:, 1].all()
    assert not rollout["next", keys.FAILURE].any()
    np.testing.assert_array_equal(rollout["next", keys.ATTEMPT][:, 1].reshape(-1).numpy(), 1)
    modes = rollout[keys.MODE].numpy()
    np.testing.assert_array_equal(modes[:, 0], np.array(om.CHEAPEST_FEASIBLE)[classes])
    np.testing.assert_array_equal(modes[:, 1], modes[:, 0])  # the second chunk continues the same plan
    np.testing.assert_array_equal(rollout["next", keys.PRIMITIVE][:, 1].argmax(-1).numpy(), modes[:, 0])
    assert rollout["next", keys.IMPLICIT_OK][:, 1].all()
    np.testing.assert_array_equal([r.hands_held for r in env.reports], [HANDS[m] for m in modes[:, 0]])
    chunks = rollout[keys.ACTION_CHUNK].numpy()  # [24, 2, L, 8]
    np.testing.assert_array_equal(chunks[:, 1, :4], chunks[:, 0, 4:])  # the plan's second half
    low, high = np.array(om.ACTION_LOW), np.array(om.ACTION_HIGH)
    assert (chunks >= low).all() and (chunks <= high).all()


def test_failures_reset_the_cube_count_attempts_and_truncate_at_the_budget():
    env = om.ObjectManipulation(batch_size=2, seed=7)
    td = env.reset()
    force_masses(env, [HEAVY, MEDIUM])
    plans = np.stack([env.plan(0, om.TWO_ARM), env.plan(1, om.ONE_ARM)])
    rest = np.r_[om.RIGHT_REST, om.LEFT_REST, om.START, om.REST_Z]
    for k in range(1, env.max_attempts + 1):
        mid, td = attempt(env, td, plans)
        assert not flag(mid, "done").any() and not flag(mid, keys.FAILURE).any()
        np.testing.assert_array_equal(flag(mid, keys.ATTEMPT), k - 1)
        assert flag(td, keys.FAILURE).all() and not flag(td, keys.SUCCESS).any()
        np.testing.assert_array_equal(flag(td, keys.ATTEMPT), k)
        np.testing.assert_array_equal(flag(td, "truncated"), k == env.max_attempts)
        if k < env.max_attempts:  # back at rest, the cube on the start pad, phase 0, nothing held
            obs = td[keys.OBSERVATION].numpy()
            np.testing.assert_allclose(obs[:, :9], np.tile(rest, (2, 1)), atol=1e-6)
            np.testing.assert_array_equal(obs[:, 9:], 0.0)
            # and the next attempt's history restarts at rest, as an episode's does
            history = td[keys.HISTORY].numpy()[:, : 2 * 8].reshape(2, 2, 8)
            np.testing.assert_allclose(history, np.tile(env.rest_action(0), (2, 2, 1)), atol=1e-6)
    assert env.verdicts == ["not_lifted", "not_lifted"]
    # after the budget's last attempt the history holds its last H = 2 waypoints and the states they reached
    history = td[keys.HISTORY].numpy().reshape(2, -1)
    np.testing.assert_allclose(history[:, : 2 * 8].reshape(2, 2, 8), plans[:, -2:], atol=1e-6)


def test_no_motion_misses():
    env = om.ObjectManipulation(batch_size=1, seed=8)
    td = env.reset()
    still = np.tile(env.rest_action(0), (1, 8, 1))
    _, end = attempt(env, td, still)
    assert flag(end, keys.FAILURE).all() and env.verdicts == ["missed"]
    assert end[keys.PRIMITIVE].argmax(-1).item() == om.PUSH  # no grip: labelled a push (that moved nothing)


def test_the_observation_does_not_reveal_the_mass():
    env = om.ObjectManipulation(batch_size=3, seed=9)
    td = env.reset()
    force_masses(env, [LIGHT, MEDIUM, HEAVY])
    obs = np.stack([env.observe(i) for i in range(3)])
    assert obs.shape == (3, om.ObjectManipulation.obs_dim)
    np.testing.assert_array_equal(obs, obs[[0, 0, 0]])
    assert td[keys.OBSERVATION].shape[-1] == 12


@pytest.mark.parametrize("batch", [1, 8])
def test_specs(batch):
    env = om.ObjectManipulation(batch_size=batch, seed=0)
    check_env_specs(env, seed=0)
    assert env.action_spec.shape[-2:] == (4, 8) and env.observation_spec[keys.HISTORY].shape[-1] == 2 * (8 + 12)
    assert env.observation_spec[keys.PRIMITIVE].shape[-1] == 3


def test_same_seed_same_scenarios_whatever_the_batch_size():
    def masses(batch, resets, seed=11):
        env = om.ObjectManipulation(batch_size=batch, seed=seed)
        for _ in range(resets):
            env.reset()
        return {e: (s["mass_class"], s["mass"]) for e, s in env.scenario_log.items()}

    one, eight = masses(1, 8), masses(8, 1)
    assert sorted(one) == sorted(eight) == list(range(8)) and one == eight
    assert masses(8, 1) == eight and masses(8, 1, seed=12) != eight


def test_dp_success_matches_the_calibration():
    """The analytic DP success of the docstring, and a short Monte Carlo of it in the physics (3 attempts, 70/20/10)."""
    p, q = np.array(om.TEST_CLASS_PROBS), np.array([0.7, 0.2, 0.1])
    per_attempt = FEASIBLE.astype(float) @ q  # success probability of one DP attempt per mass class: 1, 0.3, 0.1
    analytic = float(p @ (1 - (1 - per_attempt) ** om.ObjectManipulation.default_budget))
    assert analytic == pytest.approx(0.402, abs=5e-4)
    B = 48
    env = om.ObjectManipulation(batch_size=B, seed=13, split="val")
    td = env.reset()
    rng = np.random.default_rng(0)
    solved = np.zeros(B, dtype=bool)
    for _ in range(env.max_attempts):
        primitives = rng.choice(N, size=B, p=q)
        plans = np.stack([env.plan(i, a) for i, a in enumerate(primitives)])
        _, td = attempt(env, td, plans)
        solved |= flag(td, keys.SUCCESS)
        td = td.clone()
        if flag(td, "done").all():
            break
    classes = np.array([s["mass_class"] for s in env.scenarios])
    expected = float(np.mean((1 - (1 - per_attempt[classes]) ** env.max_attempts)))
    assert abs(solved.mean() - expected) < 4 * np.sqrt(expected * (1 - expected) / B), (solved.mean(), expected)


def test_a_stray_closed_waypoint_does_not_make_a_pick():
    """A hand grips when it closes at two waypoints or more: one stray grip keeps a push a push (and it still pushes)."""
    env = om.ObjectManipulation(batch_size=2, seed=14, execute=8)
    td = env.reset()
    force_masses(env, [HEAVY, HEAVY])
    push = env.plan(0, om.PUSH)
    stray = push.copy()
    stray[0, 7] = 1.0  # the resting left hand closes once, far from the cube
    stray[7, 3] = 1.0  # the right hand closes as it backs off
    assert om.classify_primitive(stray) == om.PUSH
    assert om.classify_primitive(np.stack([push, stray])).tolist() == [om.PUSH, om.PUSH]
    end = step(env, td, np.stack([push, stray]))
    assert flag(end, keys.SUCCESS).all() and end[keys.PRIMITIVE].argmax(-1).tolist() == [om.PUSH, om.PUSH]
    twice = push.copy()
    twice[6:, 3] = 1.0  # closing at two waypoints is a grip
    assert om.classify_primitive(twice) == om.ONE_ARM


def test_pressing_the_cube_down_does_not_load_the_grip():
    """A top grasp aimed 1.5 cm into the cube presses it onto the table (the servo pushes ~15 N): the palm's contact
    carries that push, not the weld, so the grip holds on the light cube (and the medium one still slips)."""
    env = om.ObjectManipulation(batch_size=2, seed=15, execute=8)
    td = env.reset()
    force_masses(env, [LIGHT, MEDIUM])
    plans = np.stack([env.plan(i, om.ONE_ARM) for i in range(2)])
    plans[:, 1:3, 2] -= 0.015  # the grasp pose and the close, below the cube's top face
    end = step(env, td, plans)
    np.testing.assert_array_equal(flag(end, keys.SUCCESS), [True, False])  # the light cube lifts, the medium still slips
    assert env.verdicts == ["placed", "not_lifted"]
    assert env.reports[0].peak_load < 0.8 * om.GRIP_LIMIT


def test_one_chunk_of_eight_is_one_attempt():
    """With p = L = 8 (the recipes) the demonstrator's chunk is the whole attempt: success at the first env step."""
    env = om.ObjectManipulation(batch_size=6, seed=16, split="demo", execute=8)
    start = env.reset()
    rollout = env.rollout(1, ScriptedDemonstrator(env), tensordict=start, auto_reset=False)
    assert rollout["next", keys.SUCCESS].all() and (rollout["next", keys.ATTEMPT] == 1).all()
    assert env.action_spec.shape[-2:] == (8, 8)


def test_a_holding_palm_does_not_collide_and_a_released_one_does():
    env = om.ObjectManipulation(batch_size=1, seed=17)
    env.reset()
    force_masses(env, [LIGHT])
    palm = env.layout.palms[0]
    plan = env.plan(0, om.ONE_ARM)
    env.execute(0, plan[:4])  # pre-grasp, grasp pose, close, lift
    assert env.held(0)[0] and env.models[0].geom_contype[palm] == 0 and env.models[0].geom_conaffinity[palm] == 0
    env.execute(0, plan[4:])  # carry, over the goal, lower, release
    assert not env.held(0).any() and env.models[0].geom_contype[palm] == om.scene.PALM_CONTYPE
    assert env.resting_on_goal(0)


def test_the_grasp_tolerates_the_position_noise_of_a_learned_policy():
    """Plans with N(0, (5 mm)²) on every position coordinate of every waypoint still move the cheapest mass each
    primitive moves (the guarded grasp; ``benchmarks/studies/object_manipulation_diagnosis.py`` measures larger noise)."""
    n = 12
    prims = np.repeat(np.arange(N), n)
    env = om.ObjectManipulation(batch_size=N * n, seed=18, execute=8)
    td = env.reset()
    force_masses(env, prims)  # one arm: light, two arms: medium, push: heavy
    plans = np.stack([env.plan(i, a) for i, a in enumerate(prims)])
    rng = np.random.default_rng(0)
    plans[..., om.POSITION_COLUMNS] += rng.normal(0.0, 0.005, plans[..., om.POSITION_COLUMNS].shape)
    success = flag(step(env, td, plans), keys.SUCCESS).reshape(N, n)
    assert (success.mean(1) >= 0.9).all(), success.mean(1)
