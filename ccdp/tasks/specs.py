"""A task env's TorchRL specs: what one step of B scenes observes, takes and reports.

The observation carries the policy's conditions (``observation``, ``history`` when H > 0) and what the
failure memory and the metrics read (success, failure, the implicit objective, sub-goals, the attempt and
episode counters, the final state, the primitive); the action is ``p`` waypoints within the task's bounds.
``check_env_specs`` passes on every task (``tests/test_task_*.py``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded

from ccdp import keys

if TYPE_CHECKING:
    from ccdp.tasks.base import TaskEnv


def task_specs(env: "TaskEnv") -> tuple[Composite, Bounded, Unbounded, Composite]:
    """(observation, action, reward, done) specs of ``env`` at its batch size and horizon."""
    B = env.batch_size
    flag = lambda: Binary(n=1, shape=(*B, 1), dtype=torch.bool)  # noqa: E731
    obs = {
        keys.OBSERVATION: Unbounded(shape=(*B, env.obs_dim)),
        keys.SUCCESS: flag(),
        keys.FAILURE: flag(),
        keys.IMPLICIT_OK: flag(),
        keys.IMPLICIT_COUNTS: flag(),
        keys.SUBGOAL_REACHED: flag(),
        keys.SUBGOALS: Unbounded(shape=(*B, 1), dtype=torch.long),
        keys.ATTEMPT: Unbounded(shape=(*B, 1), dtype=torch.long),
        keys.EPISODE: Unbounded(shape=(*B, 1), dtype=torch.long),
        keys.FINAL_STATE: Unbounded(shape=(*B, env.final_state_dim)),
    }
    if env.history_len:
        obs[keys.HISTORY] = Unbounded(shape=(*B, env.history_dim))
    if env.num_primitives:
        obs[keys.PRIMITIVE] = Unbounded(shape=(*B, env.num_primitives))
    low = torch.tensor(env.action_low, dtype=torch.float32).expand(*B, env.execute_len, -1)
    high = torch.tensor(env.action_high, dtype=torch.float32).expand(*B, env.execute_len, -1)
    action = Bounded(low=low.clone(), high=high.clone(), shape=(*B, env.execute_len, env.action_dim))
    done = lambda: Categorical(n=2, shape=(*B, 1), dtype=torch.bool)  # noqa: E731
    return (Composite(obs, shape=B), action, Unbounded(shape=(*B, 1)),
            Composite(done=done(), terminated=done(), truncated=done(), shape=B))
