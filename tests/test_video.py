"""Videos of an evaluation episode (ccdp.evaluate.video): a short reach2d episode of an untrained-but-built policy."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("imageio_ffmpeg")
import imageio.v2 as iio  # noqa: E402

from ccdp import keys  # noqa: E402
from ccdp.demos.dataset import record_demos  # noqa: E402
from ccdp.errors import CCDPError  # noqa: E402
from ccdp.runs.loading import TrainedRun  # noqa: E402
from ccdp.config.load import load_recipe  # noqa: E402
from ccdp.tasks import make_env  # noqa: E402
from ccdp.runs.normalizers import Normalizers  # noqa: E402
from ccdp.runs.loading import build_networks  # noqa: E402
from ccdp.evaluate.video import record_episode, roll_out_frames  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
W, H, FPS = 96, 72, 10  # small and sparse: fast under a software OpenGL


@pytest.fixture(scope="module")
def untrained_run():
    recipe = load_recipe(ROOT / "recipes" / "reach2d" / "dp.yaml", overrides=["sampler={type: ddim, steps: 4}"])
    demos, _ = record_demos("reach2d", 8, seed=0, progress=False)
    env = make_env("reach2d")
    normalizers = Normalizers.fit(demos, recipe.failures["feature"], (env.action_low, env.action_high))
    return TrainedRun(ROOT, recipe, build_networks(recipe), normalizers)


def test_record_episode_writes_a_decodable_mp4_with_motion(untrained_run, tmp_path):
    out = tmp_path / "vids" / "reach2d.mp4"
    still = tmp_path / "reach2d.png"
    assert record_episode(untrained_run, out, fps=FPS, width=W, height=H, still=still) == out
    assert out.is_file() and out.stat().st_size > 0
    assert not list(out.parent.glob(".*tmp*"))  # the temporary file was renamed
    frames = [np.asarray(f) for f in iio.get_reader(out)]
    assert len(frames) > 10
    assert all(f.shape == (H, W, 3) for f in frames)
    moved = [int((np.abs(f.astype(int) - frames[0]).max(-1) > 40).sum()) for f in frames]
    assert max(moved) >= 3  # the point moved: some pixels changed far beyond the codec's noise
    assert still.read_bytes().startswith(b"\x89PNG")
    with pytest.raises(CCDPError, match="already exists"):
        record_episode(untrained_run, out, width=W, height=H)


def test_the_video_replays_the_scored_episode(untrained_run):
    """The episode rolled out under the frame hook is the one the evaluation's collector scores."""
    from ccdp.evaluate.rollout import collect_episodes, make_eval_env, policy_seed
    from ccdp.policy.assembly import build_policy

    frames = []
    info = roll_out_frames(untrained_run, frames.append, episode=2, fps=FPS, width=W, height=H)
    video = info["rollout"]
    env = make_eval_env(untrained_run.recipe, 1, seed=0, first_episode=2)
    policy = build_policy(untrained_run, seed=policy_seed(0, "test"))
    scored = collect_episodes(env, policy, info["steps"])
    assert torch.equal(scored[keys.ACTION], video[keys.ACTION])
    assert torch.equal(scored["next", keys.OBSERVATION], video["next", keys.OBSERVATION])
    assert int(scored["next", keys.ATTEMPT][0, -1]) == info["attempts"]
    assert info["frames"] > 10 and len(frames) > info["frames"]  # the first and last frames are held


def test_missing_viz_extra_is_a_one_line_error(untrained_run, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(CCDPError, match=r"\[viz\] extra"):
        record_episode(untrained_run, tmp_path / "x.mp4")
