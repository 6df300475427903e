"""Evaluation metrics on hand-built trajectories with known answers (no training, no physics)."""

import pytest
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.evaluate.metrics import episode_metrics, wilson_interval


def trajectory(actions, failure, success, done, implicit_ok=None, implicit_counts=None, subgoals=None):
    """A collector-shaped batch [B, T] from per-step lists: one attempt per step."""
    B, T = len(actions), len(actions[0])
    col = lambda rows, dtype=torch.bool: torch.tensor(rows, dtype=dtype).reshape(B, T, 1)  # noqa: E731
    attempt = torch.cumsum(torch.ones(B, T, dtype=torch.long), 1).reshape(B, T, 1)
    nxt = {"done": col(done), keys.FAILURE: col(failure), keys.SUCCESS: col(success), keys.ATTEMPT: attempt,
           keys.IMPLICIT_OK: col(implicit_ok if implicit_ok is not None else [[True] * T] * B),
           keys.IMPLICIT_COUNTS: col(implicit_counts if implicit_counts is not None else [[True] * T] * B)}
    if subgoals is not None:
        nxt[keys.SUBGOALS] = col(subgoals, torch.long)
    return TensorDict({
        keys.ACTION_CHUNK: torch.tensor(actions, dtype=torch.float32).reshape(B, T, 1, 2),
        keys.DIVERGED: torch.zeros(B, T, 1, dtype=torch.bool),
        keys.CLIPPED_STEPS: torch.ones(B, T, 1, dtype=torch.long),
        "next": TensorDict(nxt, batch_size=[B, T]),
    }, batch_size=[B, T])


F, S = True, False
BATCH = trajectory(
    actions=[[[0, 0], [0, 0], [1, 1], [9, 9]],          # fail, fail again at the same place, succeed; then a new episode
             [[0, 0], [1, 1], [0.05, 0], [3, 3]]],      # four failures, the third within δ_z of the first
    failure=[[F, F, S, F], [F, F, F, F]],
    success=[[S, S, True, S], [S, S, S, S]],
    done=[[S, S, True, S], [S, S, S, True]],
)


def test_success_attempts_and_repeats_have_the_known_values():
    m = episode_metrics(BATCH, delta_z=0.1, key_feature_normalizer=None, feature="action")
    assert m["success"].tolist() == [True, False]
    assert m["attempts"].tolist() == [3, 4]
    # attempts made after a recorded failure: episode 0 -> attempts 2, 3; episode 1 -> attempts 2, 3, 4
    assert m["after_failure"].tolist() == [2, 3]
    # within δ_z (squared distance 0.1) of a recorded failure: [0, 0] again; [0.05, 0] (0.0025 from [0, 0])
    assert m["repeats"].tolist() == [1, 1]
    # the step after episode 0 ended (a new episode's first attempt) counts for nothing
    assert m["clipped_steps"].tolist() == [3, 4]


def test_repeat_threshold_is_squared_distance():
    m = episode_metrics(BATCH, delta_z=0.002, key_feature_normalizer=None, feature="action")
    assert m["repeats"].tolist() == [1, 0]  # 0.0025 > 0.002: no longer a repeat


def test_implicit_objective_attempt_and_episode_scopes():
    batch = trajectory(actions=[[[0, 0]] * 3] * 2, failure=[[F, S, S], [F, F, F]], success=[[S, S, True], [S] * 3],
                       done=[[S, S, True], [S, S, True]],
                       implicit_ok=[[True, False, True], [True, True, True]],
                       implicit_counts=[[False, True, True], [True, True, False]])
    per_attempt = episode_metrics(batch, 0.1, None, "action", implicit_scope="attempt")
    assert per_attempt["implicit_counted"].tolist() == [2, 2]
    assert per_attempt["implicit_ok"].tolist() == [1, 2]
    per_episode = episode_metrics(batch, 0.1, None, "action", implicit_scope="episode")
    assert per_episode["implicit_counted"].tolist() == [1, 1]
    assert per_episode["implicit_ok"].tolist() == [0, 1]  # episode 0 broke the objective once


def test_subgoals_are_read_at_the_end_of_the_first_episode():
    batch = trajectory(actions=[[[0, 0]] * 3], failure=[[S, F, S]], success=[[S, S, S]], done=[[S, True, S]],
                       subgoals=[[1, 1, 0]])
    assert episode_metrics(batch, 0.1, None, "action")["subgoals"].tolist() == [1]


@pytest.mark.parametrize("k,n,expected", [(0, 10, (0.0, 0.2775)), (5, 10, (0.2366, 0.7634)),
                                          (10, 10, (0.7225, 1.0)), (96, 100, (0.9016, 0.9843))])
def test_wilson_interval_matches_published_values(k, n, expected):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(expected[0], abs=1e-4) and hi == pytest.approx(expected[1], abs=1e-4)


def test_wilson_interval_without_trials_is_none():
    assert wilson_interval(0, 0) is None
