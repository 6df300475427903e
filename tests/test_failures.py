"""FailureMemory: per batch element, cleared at reset, drop-oldest overflow, diverged samples skipped."""

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from ccdp import keys
from ccdp.policy.memory import FailureMemory
from ccdp.tasks.key_features import registered_key_features
from ccdp.tasks import make_env

NOWHERE = (0.0, 0.95)  # between the goals of reach2d: always a failure


def _env(B, max_failures=4, max_attempts=3):
    return TransformedEnv(make_env("reach2d", batch_size=B, seed=0, max_attempts=max_attempts),
                          FailureMemory("action", 2, max_failures=max_failures))


def _act(td, targets):
    chunk = torch.as_tensor(targets, dtype=torch.float32).reshape(td.batch_size[0], 1, 2)
    td[keys.ACTION_CHUNK] = chunk
    td[keys.ACTION] = chunk
    return td


def test_specs_and_builtins():
    check_env_specs(_env(3))
    assert {"action", "final_state", "primitive", "region"} <= set(registered_key_features())


def test_records_failed_action_per_element():
    env = _env(2)
    td = env.reset()
    assert not td[keys.FAILURE_MASK].any()
    start = td[keys.OBSERVATION][1].tolist()
    # element 0 fails (nowhere); element 1 stays where it is: also a failure, with another feature
    td = env.step(_act(td, [NOWHERE, start]))["next"]
    assert td[keys.FAILURE_MASK].tolist() == [[True, False, False, False]] * 2
    assert torch.allclose(td[keys.FAILURE_FEATURES][0, 0], torch.tensor(NOWHERE))
    assert torch.allclose(td[keys.FAILURE_FEATURES][1, 0], torch.tensor(start))


def test_overflow_drops_oldest():
    env = _env(1, max_failures=2, max_attempts=10)
    td = env.reset()
    for x in (0.1, 0.2, 0.3):
        td = env.step(_act(td, [(x, 0.95)]))["next"]
    assert td[keys.FAILURE_MASK].all()
    assert torch.allclose(td[keys.FAILURE_FEATURES][0, :, 0], torch.tensor([0.2, 0.3]))


def test_diverged_sample_is_not_recorded():
    env = _env(1)
    td = env.reset()
    td = _act(td, [NOWHERE])
    td[keys.DIVERGED] = torch.tensor([[True]])
    td = env.step(td)["next"]
    assert td[keys.FAILURE].item() and not td[keys.FAILURE_MASK].any()


def test_partial_reset_clears_only_the_reset_element():
    env = _env(2)
    td = env.reset()
    td = env.step(_act(td, [NOWHERE, NOWHERE]))["next"]
    td["_reset"] = torch.tensor([[True], [False]])
    td = env.reset(td)
    assert td[keys.FAILURE_MASK].tolist() == [[False] * 4, [True, False, False, False]]


def test_inside_a_collector_memory_follows_episodes():
    env = _env(2, max_attempts=2)

    def nowhere(td):
        return _act(td, [NOWHERE] * td.batch_size[0])

    collector = Collector(env, nowhere, frames_per_batch=2 * 4, total_frames=2 * 4)
    batch = next(iter(collector))
    collector.shutdown()
    counts = batch[keys.FAILURE_MASK].sum(-1)  # memory seen by the policy at each step
    assert counts.tolist() == [[0, 1, 0, 1]] * 2  # episode of 2 failures, reset, again
