"""CCDPPolicy as a TorchRL policy: any leading batch shape, per-episode noise streams."""

from pathlib import Path

import torch
from torchrl.envs import SerialEnv, TransformedEnv

from ccdp import keys
from ccdp.demos.dataset import record_demos
from ccdp.runs.loading import TrainedRun
from ccdp.policy.assembly import build_policy
from ccdp.policy.memory import FailureMemory
from ccdp.config.load import load_recipe
from ccdp.tasks import make_env
from ccdp.runs.normalizers import Normalizers
from ccdp.runs.loading import build_networks

ROOT = Path(__file__).resolve().parents[1]


def untrained_policy(name="ccdp"):
    recipe = load_recipe(ROOT / "recipes" / "reach2d" / f"{name}.yaml", overrides=["sampler={type: ddim, steps: 4}"])
    demos, _ = record_demos("reach2d", 8, seed=0, progress=False)
    feature = recipe.failures["feature"]
    env = make_env("reach2d")
    normalizers = Normalizers.fit(demos, feature, (env.action_low, env.action_high))
    return recipe, build_policy(TrainedRun(ROOT, recipe, build_networks(recipe), normalizers), seed=0)


def memory_env(recipe, **kwargs):
    return TransformedEnv(make_env("reach2d", **kwargs), FailureMemory(recipe.failures["feature"], 2, 8))


def test_policy_runs_inside_serial_env_with_batch_2x1():
    recipe, policy = untrained_policy()
    env = SerialEnv(2, lambda: memory_env(recipe, batch_size=1))
    rollout = env.rollout(3, policy, break_when_any_done=False)
    assert rollout.batch_size[:2] == torch.Size([2, 1])
    assert rollout[keys.ACTION].shape[:2] == torch.Size([2, 1])
    assert rollout[keys.ACTION_CHUNK].shape[-2:] == (1, 2)
    env.close()


def test_an_episode_draws_the_same_actions_alone_or_in_a_batch():
    recipe, policy = untrained_policy()
    alone = memory_env(recipe, batch_size=1, first_episode=3).rollout(2, policy, break_when_any_done=False)
    policy.reseed(0)
    batch = memory_env(recipe, batch_size=5, first_episode=0).rollout(2, policy, break_when_any_done=False)
    assert torch.equal(alone[keys.ACTION_CHUNK][0], batch[keys.ACTION_CHUNK][3])
    assert not torch.equal(batch[keys.ACTION_CHUNK][0], batch[keys.ACTION_CHUNK][3])
