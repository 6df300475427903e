"""The exact avoidance target (ccdp.evaluate.oracle): demonstrated chunks drawn uniformly, rejected within δ_z of a
recorded failure, rolled out in the evaluation's env, failure memory and collector."""

import pytest
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.config.load import load_recipe
from ccdp.demos.dataset import record_demos
from ccdp.errors import CCDPError
from ccdp.evaluate.metrics import episode_metrics
from ccdp.evaluate.oracle import OraclePolicy, oracle_policy, run_demos
from ccdp.evaluate.rollout import collect_episodes, make_eval_env
from ccdp.experts import Normalizer
from ccdp.runs.loading import TrainedRun
from ccdp.tasks import task_info
from tiny_runs import ROOT

CORNERS = torch.tensor([[[-1.0, -1.0]], [[-1.0, 1.0]], [[1.0, -1.0]], [[1.0, 1.0]]])  # [M=4, L=1, d_a=2]


def failures(batch: int, recorded: torch.Tensor) -> TensorDict:
    """A policy input whose memory holds ``recorded`` [N, d_z] in every scene (two empty slots after them)."""
    n = recorded.shape[0]
    features = torch.cat([recorded, torch.zeros(2, recorded.shape[1])]).expand(batch, n + 2, -1).clone()
    mask = torch.tensor([True] * n + [False, False]).expand(batch, n + 2).clone()
    return TensorDict({"failures": {"features": features, "mask": mask}}, batch_size=[batch])


def test_a_chunk_near_a_failure_is_never_drawn_while_another_is_clear():
    oracle = OraclePolicy(CORNERS, Normalizer(2), delta_z=0.5, execute=1, seed=0)  # identity normalizer
    out = oracle(failures(64, CORNERS[:2].flatten(1)))
    assert out[keys.ACTION_CHUNK].shape == (64, 1, 2) and torch.equal(out[keys.ACTION], out[keys.ACTION_CHUNK])
    assert (out[keys.ACTION_CHUNK][:, 0, 0] == 1.0).all()  # only the two corners at x = 1 are left
    assert oracle.fallbacks == 0 and not out[keys.DIVERGED].any()
    out = oracle(failures(8, CORNERS.flatten(1)))  # every chunk failed: the first draw is kept, counted
    assert oracle.fallbacks == 8


def test_reseed_restarts_the_stream():
    oracle = OraclePolicy(CORNERS, Normalizer(2), delta_z=0.5, execute=1, seed=3)
    first = oracle(failures(16, CORNERS[:1].flatten(1)))[keys.ACTION_CHUNK].clone()
    oracle(failures(16, CORNERS[:1].flatten(1)))
    oracle.reseed(3)
    assert torch.equal(oracle(failures(16, CORNERS[:1].flatten(1)))[keys.ACTION_CHUNK], first)


def test_in_the_evaluation_env_it_never_repeats_a_failure(tmp_path):
    """reach2d's demonstrations through make_eval_env + collect_episodes: the repeat measure of ccdp eval, with the
    same normalizer and δ_z, counts no repeat (the rejection is exactly that measure)."""
    recipe = load_recipe(ROOT / "recipes" / "reach2d" / "dp.yaml")
    h = recipe.horizon
    demos, _ = record_demos("reach2d", 30, 0, history=h.history, predict=h.predict, execute=h.execute,
                            progress=False)
    low, high = task_info("reach2d").action_bounds
    z_norm = Normalizer(2 * h.predict)
    z_norm.low.copy_(torch.tensor(low * h.predict))
    z_norm.high.copy_(torch.tensor(high * h.predict))
    delta_z = float(recipe.failures["delta_z"])
    oracle = OraclePolicy(demos[keys.ACTION_CHUNK], z_norm, delta_z, execute=h.execute, seed=0)
    env = make_eval_env(recipe, 16, seed=0, split="val")
    batch = collect_episodes(env, oracle, int(recipe.eval["max_attempts"]))
    env.close()
    metrics = episode_metrics(batch, delta_z, z_norm, "action")
    assert int(metrics["after_failure"].sum()) > 0 and int(metrics["repeats"].sum()) == 0
    assert oracle.fallbacks == 0 and metrics["success"].float().mean() > 0.5


def test_oracle_policy_needs_an_action_key_feature_and_the_run_demos(tmp_path):
    run = TrainedRun(tmp_path, load_recipe(ROOT / "recipes" / "reach2d" / "dp_star.yaml"), experts={},
                     normalizers=None)
    with pytest.raises(CCDPError, match="failures.feature is 'region'"):
        oracle_policy(run, seed=0)
    with pytest.raises(CCDPError, match="no demos folder here"):
        run_demos(tmp_path)
    shared = tmp_path / "reach2d" / "demos" / "30ep-seed0"
    shared.mkdir(parents=True)
    (tmp_path / "reach2d" / "dp" / "seed0").mkdir(parents=True)
    assert run_demos(tmp_path / "reach2d" / "dp" / "seed0") == shared  # a ccdp reproduce tree's shared demos
    (tmp_path / "own" / "demos").mkdir(parents=True)
    assert run_demos(tmp_path / "own") == tmp_path / "own" / "demos"
