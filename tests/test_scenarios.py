"""Scenario streams: episode e of a split is a pure function of (task, split, seed, e); splits are disjoint."""

import numpy as np
import pytest

from ccdp.demos.dataset import record_demos
from ccdp.tasks import make_env


def scenarios(task, split, n, batch, seed=0):
    out = []
    for start in range(0, n, batch):
        env = make_env(task, batch_size=min(batch, n - start), seed=seed, split=split, first_episode=start)
        env.reset()
        out += [env.scenario_record(env.scenario_log[start + i]) for i in range(min(batch, n - start))]
    return out


def test_scenario_of_an_episode_does_not_depend_on_the_batch():
    one = scenarios("button_pressing", "test", 12, batch=1)
    many = scenarios("button_pressing", "test", 12, batch=5)
    assert all(np.array_equal(a["button"], b["button"]) for a, b in zip(one, many))


def test_later_resets_continue_the_episode_sequence():
    env = make_env("button_pressing", batch_size=2, seed=0, split="val")
    env.reset()
    env.reset()  # second reset: scenes start episodes 2 and 3
    assert env.episodes.tolist() == [2, 3]
    expected = scenarios("button_pressing", "val", 4, batch=4)
    assert np.array_equal(env.scenario_record(env.scenarios[1])["button"], expected[3]["button"])


def test_bp_test_buttons_share_no_position_with_the_demonstrations():
    data, _ = record_demos("button_pressing", 200, seed=0, progress=False)
    demo_buttons = np.unique(data["scenario", "button"].numpy(), axis=0)
    assert len(demo_buttons) == 200  # one hidden button per demonstration, stored with it
    for split in ("test", "val"):
        buttons = np.stack([s["button"] for s in scenarios("button_pressing", split, 100, batch=50)])
        gap = np.abs(buttons[:, None, :] - demo_buttons[None].astype(np.float64)).max(-1).min()
        assert gap > 1e-4, split  # no test/val button is (a float32 rounding of) a demonstrated one


def test_splits_and_seeds_are_different_streams():
    test = scenarios("button_pressing", "test", 20, batch=20)
    val = scenarios("button_pressing", "val", 20, batch=20)
    other_seed = scenarios("button_pressing", "test", 20, batch=20, seed=1)
    assert not any(np.array_equal(a["button"], b["button"]) for a in test for b in val + other_seed)


def test_demonstrations_do_not_depend_on_the_recording_batch():
    a, _ = record_demos("door_opening", 10, seed=2, batch_size=3, progress=False)
    b, _ = record_demos("door_opening", 10, seed=2, batch_size=10, progress=False)
    assert (a == b).all()


def test_unknown_split_is_refused():
    with pytest.raises(ValueError, match="split"):
        make_env("reach2d", split="train")
