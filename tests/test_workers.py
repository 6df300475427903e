"""``--workers W``: the evaluation's scenes spread over W processes (TorchRL's MultiSyncCollector) give the
results JSON of one process, byte for byte (docs/usage.md, "Devices, processes, training logs")."""

import json

import pytest
import torch

from ccdp import keys
from ccdp.cli.parser import main
from ccdp.evaluate.rollout import collect_episodes, collect_in_workers, make_eval_env, policy_seed
from ccdp.policy.assembly import build_policy
from ccdp.runs.loading import load_run
from tiny_runs import tiny_reach2d

pytestmark = pytest.mark.slow  # subprocesses or long trainings: `pytest -m "not slow"` skips them


@pytest.fixture(scope="module")
def run_two_workers(tmp_path_factory):
    """``ccdp run --workers 2`` of a tiny DP* (its region picks draw from the policy's generators too)."""
    tmp = tmp_path_factory.mktemp("workers")
    assert main(["run", str(tiny_reach2d(tmp, "dp_star")), "--out", str(tmp / "run"), "--workers", "2"]) == 0
    return tmp / "run"


def test_workers_give_the_results_json_of_one_process(run_two_workers, tmp_path):
    """5 scenes over two processes (3 + 2) write what ``eval`` in one process writes, byte for byte."""
    two = (run_two_workers / "results.json").read_text()
    assert main(["eval", str(run_two_workers), "--episodes", "5", "--out", str(tmp_path / "one.json")]) == 0
    assert (tmp_path / "one.json").read_text() == two
    result = json.loads(two)
    assert result["episodes"] == 5 and len(result["attempts"]) == len(result["scenarios"]) == 5


def test_each_worker_rolls_out_its_own_episodes_of_the_stream(run_two_workers):
    """The frames themselves, against one process rolling out the same blocks of scenes (2, 2, 1) in turn:
    episode ids, observations (each scene's start), the sampled actions and region picks, the failures.

    (The same scenes in one batch of 5 give the same results JSON, but actions that may differ in the last
    bit: a matrix product's rounding depends on its batch size, as with ``--batch-size``.)"""
    run = load_run(run_two_workers)
    steps = int(run.recipe.eval["max_attempts"])
    seed = policy_seed(0, "test")
    blocks = [(2, 2), (2, 4), (1, 6)]  # (scenes, first episode)
    one = torch.cat([collect_episodes(make_eval_env(run.recipe, n, seed=0, split="test", first_episode=first),
                                      build_policy(run, seed=seed), steps) for n, first in blocks])
    three = collect_in_workers(run, [n for n, _ in blocks], 2, 0, "test", steps, torch.device("cpu"))
    assert three.batch_size == one.batch_size == torch.Size([5, steps])
    assert three[keys.EPISODE][:, 0].flatten().tolist() == [2, 3, 4, 5, 6]
    for key in (keys.EPISODE, keys.OBSERVATION, keys.ACTION, keys.REGION, ("next", keys.FAILURE)):
        assert torch.equal(three[key], one[key]), key


def test_the_policy_spec_is_what_it_writes(run_two_workers):
    """The collectors read ``policy.spec`` instead of a trial call that would advance the noise streams."""
    run = load_run(run_two_workers)
    policy = build_policy(run, seed=0)
    env = make_eval_env(run.recipe, 3, seed=0, split="val")
    out = policy(env.reset())
    spec = policy.spec.expand(3)
    assert set(spec.keys(True, True)) == set(policy.out_keys)
    for key in policy.out_keys:
        assert out[key].shape == spec[key].shape and out[key].dtype == spec[key].dtype, key


def test_bad_worker_counts_exit_2_and_write_nothing(tmp_path, capsys):
    for args in (["eval", str(tmp_path / "RUN"), "--episodes", "5", "--out", str(tmp_path / "r.json"), "--workers", "0"],
                 ["run", str(tiny_reach2d(tmp_path)), "--out", str(tmp_path / "run"), "--workers", "two"],
                 ["reproduce", "--out", str(tmp_path / "rep"), "--tasks", "reach2d", "--workers", "-1"]):
        assert main(args) == 2
        assert "--workers" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dp.yaml"]
