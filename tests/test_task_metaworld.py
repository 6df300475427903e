"""Meta-World v3 tasks with the goal hidden (the optional extra), and the gymnasium adapter under them.

Skipped when Meta-World is not installed, except where ``CCDP_REQUIRE_METAWORLD=1`` (CI installs the extra and
sets it, so a broken install fails instead of skipping).
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

if os.environ.get("CCDP_REQUIRE_METAWORLD") != "1":
    pytest.importorskip("metaworld")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from ccdp.tasks import ScriptedDemonstrator, make_env, task_class  # noqa: E402
from ccdp.tasks.metaworld import compat  # noqa: E402

TASKS = ["metaworld_reach", "metaworld_push", "metaworld_pick_place"]
ROOT = Path(__file__).resolve().parents[1]


def test_the_mend_is_needed_and_applied():
    """MuJoCo 4's welds have 12 parameters, Meta-World 3.1.1 writes 11: when that stops being so, the mend goes."""
    assert compat.weld_width() == 12 and compat.needed()
    from metaworld.sawyer_xyz_env import SawyerMocapBase

    assert SawyerMocapBase.reset_mocap_welds is compat._reset_mocap_welds
    env = make_env("metaworld_reach").gym_env(0)
    weld = env.model.eq_data[0]
    assert np.array_equal(weld[:11], compat.METAWORLD_WELD)  # Meta-World's values, the model's 12th kept
    assert weld[11] == compat.mujoco.MjModel.from_xml_string(compat._WELD_PROBE).eq_data[0, 11]


@pytest.mark.parametrize("task", TASKS)
def test_metaworlds_scripted_expert_succeeds_on_20_seeds(task):
    """Meta-World's own expert, from Meta-World's own reset (goal visible to it), within its 500 steps."""
    import metaworld
    from metaworld import policies

    cls = task_class(task)
    env = make_env(task, split="demo").gym_env(0)
    successes = 0
    for seed in range(20):
        scenario = cls.draw_scenario(np.random.default_rng(seed))
        vec = np.r_[scenario["object"], scenario["goal"]]
        env.set_task(metaworld.Task(env_name=cls.env_name, data=pickle.dumps(
            {"env_cls": type(env), "rand_vec": vec, "partially_observable": False})))
        obs, _ = env.reset()
        policy = getattr(policies, cls.expert)()
        for _ in range(500):
            obs, _, _, _, info = env.step(policy.get_action(obs))
            if info["success"]:
                successes += 1
                break
    assert successes >= 19, f"{task}: {successes}/20"


@pytest.mark.parametrize("task", TASKS)
def test_demonstrations_succeed_when_the_task_executes_them(task):
    """The expert's waypoints, tracked by the task's controller, solve the scenario in one attempt (from rest,
    and from where a detour toward a decoy goal left the robot and the object)."""
    for detour, scenes in ((0.0, 20), (1.0, 10)):
        env = make_env(task, batch_size=scenes, seed=0, split="demo", detour=detour)
        td = ScriptedDemonstrator(env)(env.reset())
        nxt = env.step(td)["next"]
        assert nxt["success"].sum() >= scenes - 1, (task, detour, int(nxt["success"].sum()))
        assert bool(nxt["done"][nxt["success"]].all())


def test_specs_goal_hidden_and_scenario_streams():
    check_env_specs(make_env("metaworld_push", batch_size=2, seed=3, split="val"))
    env = make_env("metaworld_push", batch_size=2, seed=3, split="val")
    td = env.reset()
    assert torch.all(td["observation"][:, -3:] == 0)  # the goal is hidden, as in ML1
    goals = [s["goal"] for s in env.scenarios]
    assert not np.allclose(goals[0], goals[1])
    again = make_env("metaworld_push", batch_size=1, seed=3, split="val", first_episode=1)
    assert torch.equal(again.reset()["observation"][0], td["observation"][1])  # independent of the batch
    assert np.array_equal(again.scenarios[0]["goal"], goals[1])
    test = make_env("metaworld_push", batch_size=1, seed=3, split="test", first_episode=1)
    test.reset()
    assert not np.allclose(test.scenarios[0]["goal"], goals[1])  # splits are separate streams
    obj = task_class("metaworld_push").reset_space()
    for s in env.scenarios:  # Meta-World's own range and constraint
        vec = np.r_[s["object"], s["goal"]]
        assert np.all(vec >= obj[0]) and np.all(vec <= obj[1])
        assert np.linalg.norm(vec[:2] - vec[3:5]) >= 0.15


def test_the_next_attempt_starts_where_the_last_one_ended():
    """A failed push leaves the puck where it went and the hand where it stopped: nothing is reset."""
    env = make_env("metaworld_push", batch_size=1, seed=0, split="val")
    td = env.reset()
    goal = env.gym_env(0)._target_pos
    wrong = np.r_[np.clip(-goal[0], -0.1, 0.1), 0.8 if goal[1] > 0.85 else 0.9, goal[2]]
    chunk = env.expert_chunk(0, wrong, 8)  # the expert's waypoints toward a wrong goal
    nxt = env.step(td.set("action", torch.as_tensor(chunk, dtype=torch.float32)[None]))["next"]
    assert bool(nxt["failure"]) and not bool(nxt["done"])
    puck = nxt["final_state"][0].numpy()
    assert np.linalg.norm(puck[:2] - td["observation"][0, 4:6].numpy()) > 0.1  # the puck moved ...
    assert np.allclose(nxt["observation"][0, 4:7].numpy(), puck, atol=1e-6)  # ... and stays there
    assert np.linalg.norm(nxt["observation"][0, :3].numpy() - td["observation"][0, :3].numpy()) > 0.1


def _failed_reach(retreat: bool, goal=None):
    """One reach attempt up and away from every goal; ``goal`` (white box) moves the hidden goal first. Returns
    the env, the attempt's start, its outcome, and the hand positions the frame hook saw (the attempt's, then the
    way back's)."""
    env = make_env("metaworld_reach", batch_size=1, seed=0, split="val", retreat=retreat)
    td = env.reset()
    if goal is not None:
        env.gym_env(0)._target_pos = np.asarray(goal, dtype=np.float64)
    start = td["observation"][0, :3].numpy().copy()
    chunk = np.tile(np.r_[start + np.r_[0.0, 0.0, 0.3], -1.0], (8, 1))  # up, then sideways, high above the goals
    chunk[4:, :3] = np.r_[start[0] + 0.4, start[1] + 0.1, start[2] + 0.3]
    seen = []
    env.frame_hook = lambda i: seen.append(env.observe(i)[:3].copy())
    nxt = env.step(td.set("action", torch.as_tensor(chunk, dtype=torch.float32)[None]))["next"]
    return env, start, nxt, np.asarray(seen)


def test_reach_retreats_to_its_start_pose_after_a_failure_and_the_way_back_does_not_count():
    """On reach the hand returns to the rest pose after a failed attempt, through the physics, and a goal on the
    way back does not make the attempt a success. With ``retreat=False`` it stays where the attempt ended."""
    env, start, nxt, seen = _failed_reach(retreat=True)
    assert bool(nxt["failure"]) and not bool(nxt["success"])
    assert np.linalg.norm(nxt["observation"][0, :3].numpy() - env.gym_env(0).hand_init_pos) < 0.01
    attempt_end = nxt["final_state"][0].numpy()
    way_back = seen[np.linalg.norm(seen - attempt_end, axis=1).argmin():]
    on_the_way = way_back[len(way_back) // 2]  # a point the hand passes only on its way back
    assert np.linalg.norm(seen[: len(seen) - len(way_back)] - on_the_way, axis=1).min() > 0.1
    _, _, nxt, _ = _failed_reach(retreat=True, goal=on_the_way)
    assert bool(nxt["failure"]) and not bool(nxt["success"])
    env, start, nxt, _ = _failed_reach(retreat=False)
    hand = nxt["observation"][0, :3].numpy()
    assert np.allclose(hand, nxt["final_state"][0].numpy(), atol=1e-6) and np.linalg.norm(hand - start) > 0.3
    assert not make_env("metaworld_push").retreat and make_env("metaworld_reach").retreat


@pytest.mark.parametrize("task", TASKS)
def test_predict_final_state_against_the_physics(task):
    """Where a chunk ends (its last waypoint) against where the attempt ended, on the demonstrations."""
    env = make_env(task, batch_size=10, seed=1, split="demo", detour=0.5)
    td = ScriptedDemonstrator(env)(env.reset())
    nxt = env.step(td)["next"]
    predicted = torch.as_tensor(task_class(task).predict_final_state(td["action_chunk"].numpy()))
    error = (predicted - nxt["final_state"]).norm(dim=-1)
    assert error.median() < 0.06 and error.max() < 0.25, error


def test_dp_star_regions_are_goal_cells():
    cls = task_class("metaworld_reach")
    low, high = cls.goal_range()
    assert cls.num_modes == int(np.prod(cls.goal_bins))
    corners = {cls.goal_cell(low + (high - low) * np.array(f)) for f in
               [(0.1, 0.5, 0.1), (0.9, 0.5, 0.1), (0.1, 0.5, 0.5), (0.9, 0.5, 0.5), (0.1, 0.5, 0.9), (0.9, 0.5, 0.9)]}
    assert corners == set(range(cls.num_modes))


def test_without_the_extra_a_recipe_is_refused_naming_it():
    code = ("import sys; sys.modules['metaworld'] = None; from ccdp.cli.parser import main; "
            "sys.exit(main(['recipe', 'check', 'recipes/metaworld_push/dp.yaml']))")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
    assert run.stderr.strip().splitlines() == [
        "error: recipes/metaworld_push/dp.yaml: task: task 'metaworld_push' needs the metaworld extra "
        "(README, \"Meta-World\"): module 'metaworld' is not installed"]


def test_exact_avoidance_target_and_random_search_at_the_budgets():
    from ccdp.evaluate.ideal_search import ideal_curves

    for task in TASKS:
        budget = task_class(task).default_budget
        curves = ideal_curves(task, budget)
        exact, random = np.asarray(curves["exact avoidance"]), np.asarray(curves["random search"])
        assert len(exact) == len(random) == budget
        assert np.all(np.diff(exact) >= 0) and np.all(np.diff(random) >= 0)
        assert exact[-1] >= 0.895 and exact[-1] > random[-1] + 0.05, (task, exact[-1], random[-1])


def _collect_with_minari(tmp_path, monkeypatch, scenarios, goal_visible=True):
    """Record one episode per scenario with Minari's own DataCollector on the raw reach-v3 env, driven by
    Meta-World's scripted expert; returns the dataset folder (its ``data/`` inside)."""
    pytest.importorskip("jax")  # Minari's DataCollector needs it (minari[create])
    import metaworld
    from metaworld import policies
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS
    from minari import DataCollector

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    raw = ALL_V3_ENVIRONMENTS["reach-v3"]()
    collector = DataCollector(raw, record_infos=False)  # Meta-World's reset info has none of its step keys
    for i, scenario in enumerate(scenarios):
        raw.set_task(metaworld.Task(env_name="reach-v3", data=pickle.dumps({
            "env_cls": type(raw), "rand_vec": np.r_[scenario["object"], scenario["goal"]],
            "partially_observable": not goal_visible})))
        obs, _ = collector.reset(seed=i)
        policy = policies.SawyerReachV3Policy()
        goal = np.asarray(scenario["goal"])
        for _ in range(100):
            obs, *_ = collector.step(policy.get_action(np.r_[obs[:-3], goal]))
    dataset = collector.create_dataset(dataset_id="metaworld/reach-v3-expert-v0", algorithm_name="scripted")
    return Path(dataset.spec.data_path).parent


def test_a_dataset_minari_recorded_on_the_raw_env_imports_and_trains(tmp_path, monkeypatch):
    """Minari's DataCollector on reach-v3 (the goal visible in its observations), cut into the task's decisions
    by ``ccdp demos import``: each first decision is what ccdp's own demonstrator records in that scenario, and
    ``ccdp train --demos`` trains on it."""
    from ccdp.cli.parser import main
    from ccdp.demos.dataset import load_demos

    env = make_env("metaworld_reach", batch_size=4, seed=0, split="demo")
    demonstrated = ScriptedDemonstrator(env)(env.reset())
    folder = _collect_with_minari(tmp_path, monkeypatch, env.scenarios)
    out = tmp_path / "demos"
    assert main(["demos", "import", str(folder), "--task", "metaworld_reach", "--out", str(out)]) == 0
    data, meta = load_demos(out, task="metaworld_reach")
    first = torch.stack([torch.nonzero(data["episode"] == e)[0, 0] for e in range(4)])
    assert torch.allclose(data["action_chunk"][first], demonstrated["action_chunk"], atol=1e-6)
    assert torch.allclose(data["observation"][first], demonstrated["observation"], atol=1e-6)
    assert torch.all(data["observation"][:, -3:] == 0)  # hidden again, as the task hides it
    assert np.allclose(data["scenario", "goal"][first].numpy(), [s["goal"] for s in env.scenarios], atol=1e-6)
    assert meta["episodes"] == 4 and meta["seed"] is None
    recipe = ROOT / "recipes" / "metaworld_reach" / "dp.yaml"
    assert main(["train", str(recipe), "--demos", str(out), "--out", str(tmp_path / "run"), "--quick",
                 "--set", "train.steps=20"]) == 0
    assert (tmp_path / "run" / "TRAINED").is_file()


def test_a_raw_dataset_with_the_goal_hidden_is_refused_naming_why(tmp_path, monkeypatch, capsys):
    from ccdp.cli.parser import main

    env = make_env("metaworld_reach", batch_size=1, seed=0, split="demo")
    env.reset()
    folder = _collect_with_minari(tmp_path, monkeypatch, env.scenarios, goal_visible=False)
    assert main(["demos", "import", str(folder), "--task", "metaworld_reach", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "episode 0: the goal is zeroed" in err[0] and "partially_observable=False" in err[0]
    assert not (tmp_path / "x").exists()
