"""The gymnasium adapter example of docs/gym_tasks.md (the README links it), run as it stands: a user's GymTask on Meta-World's reach-v3."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
import torch

if os.environ.get("CCDP_REQUIRE_METAWORLD") != "1":
    pytest.importorskip("metaworld")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from ccdp.tasks import ScriptedDemonstrator, make_env, registered_tasks  # noqa: E402

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "gym_tasks.md"


def guide_gym_block() -> str:
    section = GUIDE.read_text().split("# Any gymnasium env as a task", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_guide_example_is_a_working_task():
    if "my_reach" not in registered_tasks():
        exec(compile(guide_gym_block(), "docs/gym_tasks.md", "exec"), {"__name__": "guide_example"})
    check_env_specs(make_env("my_reach", batch_size=2, seed=0))
    env = make_env("my_reach", batch_size=4, seed=0, split="demo")
    td = env.reset()
    assert torch.all(td["observation"][:, -3:] == 0)  # the goal is hidden
    nxt = env.step(ScriptedDemonstrator(env)(td))["next"]
    assert bool(nxt["success"].all())  # the straight-line demonstrator reaches the goal in one attempt
    wrong = td.clone().set("action", torch.tensor([[-0.4, 0.5, 0.4, -1.0]]).expand(4, 8, 4).clone())
    fail = make_env("my_reach", batch_size=4, seed=0, split="demo")
    out = fail.step(wrong.set("observation", fail.reset()["observation"]))["next"]
    assert bool(out["failure"].all()) and not bool(out["done"].any())
    assert torch.allclose(out["final_state"], out["observation"][:, :3])  # the attempt ended where the hand is
