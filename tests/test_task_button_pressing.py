"""button_pressing: real MuJoCo physics decides success (the button joint's travel), not a distance test."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import ccdp.tasks.button_pressing as bp
from ccdp import keys
from ccdp.tasks.base import mujoco
from ccdp.tasks.demonstrator import ScriptedDemonstrator

CORNERS_AND_CENTRE = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5), (0.0, 0.0)]


def place_button(env, i, xy):
    """Put scene ``i``'s hidden button at ``xy`` (through the task's own scenario hook)."""
    env.scenarios[i] = {"button": np.asarray(xy, dtype=float)}
    env.apply_scenario(i, env.scenarios[i])
    mujoco.mj_forward(env.models[i], env.datas[i])


def press(env, targets):
    """One env step (after reset and place_button) pressing ``targets`` [B, 2]; returns its "next" tensordict."""
    action = torch.as_tensor(np.asarray(targets), dtype=torch.float32).reshape(env.batch_size[0], 1, 2)
    return env.step(TensorDict({keys.ACTION: action}, batch_size=env.batch_size))["next"]


def test_mjcf_matches_the_module_constants():
    env = bp.ButtonPressing(batch_size=1)
    model = env.models[0]
    radius, half_height = model.geom("cap").size[:2]
    assert radius == pytest.approx(bp.CAP_RADIUS)
    assert model.geom("cap").pos[2] + half_height == pytest.approx(bp.CAP_PROTRUSION)
    assert model.geom("tip").size[0] == pytest.approx(bp.TIP_RADIUS)
    assert tuple(model.joint("button").range) == pytest.approx((-bp.BUTTON_TRAVEL, 0.0))
    assert bp.ButtonPressing.action_low == bp.AREA_LOW and bp.ButtonPressing.action_high == bp.AREA_HIGH


def test_pressing_the_button_succeeds_at_the_corners_and_the_centre():
    env = bp.ButtonPressing(batch_size=len(CORNERS_AND_CENTRE), seed=0)
    env.reset()
    for i, xy in enumerate(CORNERS_AND_CENTRE):
        place_button(env, i, xy)
    out = press(env, CORNERS_AND_CENTRE)
    assert out[keys.SUCCESS].all() and not out[keys.FAILURE].any()
    assert out["terminated"].all() and out["done"].all() and not out["truncated"].any()
    assert (out[keys.ATTEMPT] == 1).all()
    travels = np.array([p.travel for p in env.last_press])
    assert (travels > bp.BUTTON_TRAVEL * 0.95).all()  # pressed all the way down
    np.testing.assert_allclose(out[keys.FINAL_STATE].numpy(), CORNERS_AND_CENTRE, atol=1e-6)


def test_a_press_on_the_panel_fails_moves_nothing_and_returns_the_finger_to_rest():
    env = bp.ButtonPressing(batch_size=4, seed=0)
    env.reset()
    buttons = np.array([(0.2, 0.1), (-0.3, 0.4), (0.4, -0.4), (-0.1, -0.2)])
    bearings = np.array([0.0, 1.5 * np.pi, np.pi, 0.5 * np.pi])
    targets = np.clip(buttons + 0.3 * np.c_[np.cos(bearings), np.sin(bearings)], bp.AREA_LOW, bp.AREA_HIGH)
    assert (np.linalg.norm(targets - buttons, axis=1) > 0.29).all()
    for i, xy in enumerate(buttons):
        place_button(env, i, xy)
    out = press(env, targets)
    assert out[keys.FAILURE].all() and not out[keys.SUCCESS].any() and not out["done"].any()
    assert (out[keys.ATTEMPT] == 1).all()
    for result in env.last_press:
        assert result.travel < 1e-4  # the button did not move
        assert result.lowest_z == pytest.approx(bp.TIP_RADIUS, abs=3e-3)  # the panel stopped the tip
    rest = np.r_[bp.REST_XY, bp.REST_Z]
    np.testing.assert_allclose(out[keys.OBSERVATION].numpy(), np.tile(rest, (4, 1)), atol=1e-6)
    np.testing.assert_allclose(out[keys.FINAL_STATE].numpy(), targets, atol=1e-6)


def test_effective_press_radius_is_measured_by_the_physics():
    """At every bearing a press r - 0.01 from the centre succeeds and one r + 0.02 away fails."""
    r = bp.EFFECTIVE_PRESS_RADIUS
    bearings = np.linspace(0.0, 2.0 * np.pi, 4, endpoint=False) + 0.3
    offsets = np.r_[r - 0.01, r + 0.02]
    env = bp.ButtonPressing(batch_size=len(bearings) * len(offsets), seed=0)
    env.reset()
    button = np.array([0.05, -0.1])
    targets = np.array([button + d * np.array([np.cos(a), np.sin(a)]) for d in offsets for a in bearings])
    for i in range(len(targets)):
        place_button(env, i, button)
    success = press(env, targets)[keys.SUCCESS].reshape(len(offsets), len(bearings)).numpy()
    assert success[0].all(), "presses at r - 0.01 must push the button past its threshold"
    assert not success[1].any(), "presses at r + 0.02 must miss it"


def test_the_demonstrator_always_succeeds_at_its_first_press():
    env = bp.ButtonPressing(batch_size=40, seed=1)
    demonstrator = ScriptedDemonstrator(env)
    rollout = env.rollout(2, demonstrator, break_when_any_done=False)  # 80 scenarios (auto partial reset)
    assert rollout["next", keys.SUCCESS].all()
    assert (rollout["next", keys.ATTEMPT] == 1).all()
    assert (rollout[keys.MODE] == 0).all()
    targets = rollout[keys.ACTION].reshape(-1, 2).numpy()
    assert (np.abs(targets) <= 0.5 + 1e-6).all()
    assert np.abs(targets.mean(axis=0)).max() < 0.12  # spread over the area, not clustered
    assert targets.std(axis=0).min() > 0.2  # uniform on [-0.5, 0.5] has std 0.29


def test_demonstrations_press_within_the_jitter_of_the_button():
    env = bp.ButtonPressing(batch_size=8, seed=2)
    env.reset()
    for i in range(8):
        chunk = env.demonstrate(i, predict=1).chunk
        assert chunk.shape == (1, 2)
        assert np.linalg.norm(chunk[0] - env.scenarios[i]["button"]) <= bp.DEMO_JITTER + 1e-12


def test_seeded_scenarios_repeat():
    def draw(seed):
        env = bp.ButtonPressing(batch_size=6, seed=seed)
        td = env.reset()
        td[keys.ACTION] = torch.full((6, 1, 2), 0.1)
        out = env.step(td)["next"]
        return np.stack([s["button"] for s in env.scenarios]), out[keys.SUCCESS].clone(), td[keys.OBSERVATION]

    buttons_a, success_a, obs_a = draw(7)
    buttons_b, success_b, obs_b = draw(7)
    buttons_c, _, _ = draw(8)
    np.testing.assert_array_equal(buttons_a, buttons_b)
    assert torch.equal(success_a, success_b) and torch.equal(obs_a, obs_b)
    assert np.abs(buttons_a - buttons_c).max() > 0.05
    assert (np.abs(buttons_a) <= 0.5).all()


@pytest.mark.parametrize("batch", [1, 8])
def test_env_specs(batch):
    check_env_specs(bp.ButtonPressing(batch_size=batch, seed=0))


def test_episode_truncates_at_the_budget():
    env = bp.ButtonPressing(batch_size=2, seed=0, max_attempts=3)
    td = env.reset()
    place_button(env, 0, (0.4, 0.4))
    place_button(env, 1, (-0.4, 0.3))
    td[keys.ACTION] = torch.tensor([[[-0.4, -0.4]], [[0.4, -0.3]]])
    for attempt in range(1, 4):
        out = env.step(td)["next"]
        assert out[keys.FAILURE].all() and (out[keys.ATTEMPT] == attempt).all()
        assert out["truncated"].all() == (attempt == 3) and out["done"].all() == (attempt == 3)
        assert not out["terminated"].any()
