"""reach2d: the Fig. 3 toy as a real MuJoCo task."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from ccdp import keys
from ccdp.tasks import ScriptedDemonstrator, make_env
from ccdp.tasks.reach2d import GOALS


@pytest.mark.parametrize("B", [1, 8])
def test_specs(B):
    check_env_specs(make_env("reach2d", batch_size=B, seed=0))


def _press(env, targets):
    td = env.reset()
    td[keys.ACTION] = torch.as_tensor(targets, dtype=torch.float32).reshape(env.batch_size[0], 1, 2)
    return env.step(td)["next"]


def test_open_goal_succeeds_blocked_goal_fails():
    env = make_env("reach2d", batch_size=16, seed=3)
    env.reset()
    # aim every scene at its first open and its first blocked goal, read the physics
    open_goal = [int(np.flatnonzero(~s["blocked"])[0]) for s in env.scenarios]
    nxt = _press_from_current(env, GOALS[open_goal])
    assert nxt[keys.SUCCESS].all() and not nxt[keys.FAILURE].any()
    env.reset()
    blocked = [np.flatnonzero(s["blocked"]) for s in env.scenarios]
    rows = [i for i, b in enumerate(blocked) if len(b)]
    assert rows, "the scenario distribution blocks goals"
    targets = [GOALS[b[0]] if len(b) else env.scenarios[i]["start"] for i, b in enumerate(blocked)]
    nxt = _press_from_current(env, targets)
    assert not nxt[keys.SUCCESS][rows].any() and nxt[keys.FAILURE][rows].all()
    # the lid stopped the robot before the goal: a physical contact, not a rule
    reached = nxt[keys.FINAL_STATE][rows]
    dist = torch.linalg.norm(reached - torch.as_tensor(np.stack([GOALS[blocked[i][0]] for i in rows])).float(), dim=-1)
    assert (dist > 0.15).all()


def _press_from_current(env, targets):
    td = env._observation_td(np.zeros((env.batch_size[0], 2)))  # current observation, no reset
    td[keys.ACTION] = torch.as_tensor(np.asarray(targets), dtype=torch.float32).reshape(-1, 1, 2)
    return env.step(td)["next"]


def test_failure_returns_home_and_counts_attempts():
    env = make_env("reach2d", batch_size=1, seed=0, max_attempts=2)
    td = env.reset()
    start = td[keys.OBSERVATION].clone()
    td[keys.ACTION] = torch.tensor([[[0.0, 0.9]]])  # between goals: nothing there
    nxt = env.step(td)["next"]
    assert nxt[keys.FAILURE].item() and nxt[keys.ATTEMPT].item() == 1 and not nxt["done"].item()
    assert torch.allclose(nxt[keys.OBSERVATION], start, atol=1e-6)
    nxt[keys.ACTION] = torch.tensor([[[0.0, 0.9]]])
    nxt2 = env.step(nxt)["next"]
    assert nxt2["truncated"].item() and nxt2["done"].item() and not nxt2["terminated"].item()


def test_demonstrator_always_succeeds_with_skewed_goals():
    env = make_env("reach2d", batch_size=64, seed=1, blocking=False)
    td = env.reset()
    td = ScriptedDemonstrator(env)(td)
    nxt = env.step(td)["next"]
    assert nxt[keys.SUCCESS].all()
    counts = torch.bincount(td[keys.MODE], minlength=4)
    assert counts[0] > counts[1] > counts[3]  # 0.55 / 0.25 / 0.08


def test_seeded_scenarios_repeat():
    a = make_env("reach2d", batch_size=8, seed=5)
    b = make_env("reach2d", batch_size=8, seed=5)
    c = make_env("reach2d", batch_size=8, seed=6)
    ta, tb, tc = a.reset(), b.reset(), c.reset()
    assert torch.equal(ta[keys.OBSERVATION], tb[keys.OBSERVATION])
    assert all((x["blocked"] == y["blocked"]).all() for x, y in zip(a.scenarios, b.scenarios))
    assert not torch.equal(ta[keys.OBSERVATION], tc[keys.OBSERVATION])


def _exact_success(avoid: bool) -> float:
    """Success within the budget for a sampler drawing goals with the demonstrated frequencies, over the
    scenario distribution (all-blocked patterns redrawn): with replacement (DP) or never repeating a
    failed goal (exact avoidance)."""
    import itertools

    import numpy as np

    from ccdp.tasks.reach2d import BLOCK_PROBABILITIES, DEMO_FREQUENCIES, Reach2D

    budget, total, mass = Reach2D.default_budget, 0.0, 0.0
    for blocked in itertools.product([False, True], repeat=len(DEMO_FREQUENCIES)):
        blocked = np.array(blocked)
        if blocked.all():
            continue
        weight = np.prod(np.where(blocked, BLOCK_PROBABILITIES, 1 - BLOCK_PROBABILITIES))
        if avoid:  # P(the first `budget` distinct draws are all blocked), without replacement
            fail = 0.0  # fewer blocked goals than attempts: an open goal is always reached
            for order in itertools.permutations(np.flatnonzero(blocked), budget):
                p, left = 1.0, 1.0
                for g in order:
                    p, left = p * DEMO_FREQUENCIES[g] / left, left - DEMO_FREQUENCIES[g]
                fail += p
        else:
            fail = DEMO_FREQUENCIES[blocked].sum() ** budget
        total, mass = total + weight * (1 - fail), mass + weight
    return total / mass


def test_scenarios_discriminate_between_ignoring_and_avoiding_failures():
    # the figures of the module docstring and the README: DP ≈ 0.55, exact avoidance ≈ 0.86
    assert abs(_exact_success(avoid=False) - 0.55) < 0.01
    assert abs(_exact_success(avoid=True) - 0.86) < 0.01
