"""An evaluation's scenes idle after their first episode: no physics for the frames the metrics never read, and
the same results."""

from __future__ import annotations

import numpy as np
import pytest

from ccdp.config.load import load_recipe
from ccdp.evaluate import rollout
from ccdp.evaluate.metrics import episode_metrics
from ccdp.evaluate.rollout import COLLECTOR_OPTIONS, make_eval_env
from ccdp.tasks import ScriptedDemonstrator, make_env
from tiny_runs import ROOT, tiny_reach2d


def _count_executes(monkeypatch) -> list[int]:
    """Count reach2d's chunk executions (its physics)."""
    from ccdp.tasks.reach2d import Reach2D

    calls, original = [0], Reach2D.execute

    def counted(self, i, chunk):
        calls[0] += 1
        return original(self, i, chunk)

    monkeypatch.setattr(Reach2D, "execute", counted)
    return calls


def collect_episodes(env, policy, max_steps: int):
    """``B × max_steps`` frames of a TorchRL collector -> [B, max_steps], as the evaluation collects them."""
    from torchrl.collectors import Collector

    B = env.batch_size[0]
    collector = Collector(env, policy, frames_per_batch=B * max_steps, total_frames=B * max_steps,
                          **COLLECTOR_OPTIONS)
    batch = next(iter(collector))
    collector.shutdown()
    return batch.reshape(B, max_steps)


def test_a_solved_scene_runs_no_more_physics_and_the_metrics_are_unchanged(monkeypatch):
    """The scripted demonstrator solves every reach2d scene at its first chunk: with idling the collector's
    other B × (max_steps − 1) frames execute nothing; without it every frame does. The metrics agree."""
    recipe = load_recipe(ROOT / "recipes" / "reach2d" / "dp.yaml")
    calls = _count_executes(monkeypatch)
    env = make_eval_env(recipe, 6, seed=0)
    batch = collect_episodes(env, ScriptedDemonstrator(env.base_env), max_steps=5)
    idle_calls = calls[0]
    metrics = episode_metrics(batch, 0.1, None)
    assert bool(metrics["success"].all()) and metrics["attempts"].tolist() == [1] * 6
    assert idle_calls == 6 and bool(env.base_env._idle.all())

    calls[0] = 0
    busy = rollout.TransformedEnv(make_env("reach2d", batch_size=6, seed=0, split="test"),
                                  env.transform.clone())
    batch = collect_episodes(busy, ScriptedDemonstrator(busy.base_env), max_steps=5)
    assert calls[0] == 6 * 5  # every scene played new episodes until the collector had its frames
    again = episode_metrics(batch, 0.1, None)
    assert all(np.array_equal(metrics[k].numpy(), again[k].numpy()) for k in metrics)


@pytest.mark.slow
def test_a_trained_run_gives_the_same_results_with_and_without_idling(tmp_path, monkeypatch):
    from ccdp.cli.parser import main
    from ccdp.evaluate.rollout import evaluate

    from ccdp.evaluate.settings import with_sampling_overrides
    from ccdp.runs.loading import load_run

    assert main(["run", str(tiny_reach2d(tmp_path, "dp_star", episodes=4)), "--out", str(tmp_path / "run")]) == 0
    run = with_sampling_overrides(load_run(tmp_path / "run"), ["eval.max_attempts=10"])
    idle = evaluate(run, 20, progress=False)
    make = rollout.make_env
    monkeypatch.setattr(rollout, "make_env", lambda *a, episodes_per_scene=None, **k: make(*a, **k))
    busy = evaluate(run, 20, progress=False)
    assert idle == busy
    assert any(a < idle["max_attempts"] for a in idle["attempts"])  # some scenes did idle
