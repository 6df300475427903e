"""The gymnasium adapter example of docs/gym_tasks.md (the README links it), run as it stands: a user's GymTask on Meta-World's reach-v3."""

from __future__ import annotations

import json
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
    assert out["final_state"].shape == (4, 0)  # the task reports no final state: it has no key-feature code


def guide_recipe_block() -> str:
    section = GUIDE.read_text().split("# Any gymnasium env as a task", 1)[1]
    return re.search(r"```yaml\n(.*?)```", section, re.S).group(1)


TINY = ["demos.episodes=12", "train.steps=60", "experts.recovery.train.steps=60", "diffusion.steps=10",
        "experts.recovery.data.states=8", "experts.recovery.data.actions_per_state=10", "failures.encoder.steps=50",
        "candidates.count=2", "eval.episodes=3", "eval.batch_size=3", "eval.max_attempts=3",
        "experts.prior.hidden=[32, 32]", "experts.state.hidden=[32, 32]", "experts.recovery.hidden=[32, 32]"]


def test_the_guide_task_trains_ccdp_with_no_key_feature_code(tmp_path, monkeypatch):
    """The guide's module as a plugin and its recipe (the key feature learned), trained small and rolled out."""
    (tmp_path / "my_reach.py").write_text(guide_gym_block())
    monkeypatch.syspath_prepend(str(tmp_path))
    recipe = guide_recipe_block().replace("extends: recipes/", f"extends: {GUIDE.parents[1] / 'recipes'}/")
    (tmp_path / "my_reach.yaml").write_text(recipe)
    from ccdp.cli.parser import main

    overrides = [arg for item in TINY for arg in ("--set", item)]
    assert main(["train", str(tmp_path / "my_reach.yaml"), "--out", str(tmp_path / "run"), *overrides]) == 0
    assert main(["eval", str(tmp_path / "run"), "--out", str(tmp_path / "results.json")]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["task"] == "my_reach" and results["repeat_feature"] == "learned" and results["episodes"] == 3
