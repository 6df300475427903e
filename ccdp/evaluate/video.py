"""Videos of evaluation episodes: ``ccdp eval RUN --video FILE.mp4`` and ``ccdp reproduce --videos``.

:func:`record_episode` replays one episode of a trained run exactly as the evaluation scored it: a
B = 1 eval env started at that episode of the split's scenario stream (its hidden scenario is a pure
function of task, split, seed and episode id) and the run's policy under the evaluation's noise seed
(the policy draws each episode's noise from a generator keyed by the episode id), rolled out to the
end of the episode. While it runs, the task env's frame hook (:meth:`TaskEnv.physics_step`,
:meth:`TaskEnv.frame`) renders scene 0 every ``frame_every`` physics substeps, chosen from the model's
timestep so that the video plays in (about) real time at ``fps``, and once after every kinematic move.
Frames are rendered from a scratch ``MjData`` (qpos and mocap poses copied, kinematics recomputed), so
recording never touches the simulated state: the video shows the very physics the evaluation ran.

The MP4 is H.264 through imageio's ffmpeg plugin (the ``[viz]`` extra bundles the binary); it is
written to a temporary file and renamed, and an existing file is kept unless ``overwrite=True``.
:func:`save_still` writes one frame from the middle of the episode as a PNG (for the README).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ccdp.errors import CCDPError
from ccdp.util.files import writing

import mujoco  # noqa: E402  (ccdp/__init__.py sets MUJOCO_GL=egl before any mujoco import)

VIZ_MESSAGE = "video needs the [viz] extra: pip install -e '.[viz]'"
HOLD_SECONDS = 0.5  # the first and the last frame are held this long, so the setup and the outcome show
STILL_POOL = 64  # frames kept in memory to pick the middle one from (bounded memory for long episodes)


def _imageio():
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (the bundled ffmpeg binary)
    except ImportError:
        raise CCDPError(VIZ_MESSAGE) from None
    return iio


def ensure_headless_gl() -> None:
    """Make mujoco's offscreen renderer use EGL when it picked GLFW but there is no display.

    ``ccdp/__init__.py`` sets ``MUJOCO_GL=egl``, but only if nothing imported mujoco first: importing
    ``torchrl.envs`` does, so a script (or a test session) that imports torchrl before ccdp gets mujoco's
    default GLFW backend, which cannot open a context without ``$DISPLAY``.
    """
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    from mujoco.rendering.classic import gl_context

    current = getattr(gl_context, "GLContext", None)
    if current is None or getattr(current, "__module__", "").startswith("mujoco.glfw"):
        try:
            from mujoco.egl import GLContext
        except ImportError:  # PYOPENGL_PLATFORM set to something else: leave mujoco's choice
            return
        gl_context.GLContext = GLContext


def pick_camera(model: "mujoco.MjModel", camera: str | int | None = None) -> str | int:
    """``camera`` if given, else the task's ``overview`` camera, else its first named camera, else the free one."""
    names = [model.camera(c).name for c in range(model.ncam)]
    if camera is not None:
        if isinstance(camera, str) and camera not in names:
            raise CCDPError(f"camera {camera!r}: not in the task's scene (cameras: {', '.join(names) or 'none'})")
        return camera
    if "overview" in names:
        return "overview"
    return names[0] if names else -1


class SceneRenderer:
    """Renders one scene of a task env through one ``mujoco.Renderer``, kept open until :meth:`close`.

    Calling it (``renderer(i)``, the env's frame-hook signature) renders scene ``scene`` and hands the
    picture [height, width, 3] uint8 to ``sink``; other scenes are ignored. The scene's ``MjData`` is
    only read: its positions are copied into a scratch ``MjData`` whose kinematics are recomputed, so a
    frame is up to date after a kinematic move and the simulation is left bit-for-bit as it was.
    """

    def __init__(self, env, sink: Callable[[np.ndarray], None], *, scene: int = 0, width: int = 480,
                 height: int = 360, camera: str | int | None = None, shadows: bool | None = None):
        self.env, self.sink, self.scene = env, sink, int(scene)
        self.model, self.data = env.models[self.scene], env.datas[self.scene]
        self.camera = pick_camera(self.model, camera)
        vis = self.model.vis.global_  # the offscreen buffer must hold the picture (visual only: no physics)
        vis.offwidth, vis.offheight = max(vis.offwidth, int(width)), max(vis.offheight, int(height))
        self.scratch = mujoco.MjData(self.model)
        ensure_headless_gl()
        self.renderer = mujoco.Renderer(self.model, height=int(height), width=int(width))
        if shadows is None:
            shadows = not software_gl()
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self.frames = 0

    def render(self) -> np.ndarray:
        model, data, scratch = self.model, self.data, self.scratch
        scratch.qpos[:] = data.qpos
        scratch.mocap_pos[:] = data.mocap_pos
        scratch.mocap_quat[:] = data.mocap_quat
        mujoco.mj_kinematics(model, scratch)
        mujoco.mj_camlight(model, scratch)
        self.renderer.update_scene(scratch, camera=self.camera)
        return self.renderer.render()

    def __call__(self, i: int) -> None:
        if i == self.scene:
            self.sink(self.render())
            self.frames += 1

    def close(self) -> None:
        self.renderer.close()


def software_gl() -> bool:
    """Whether the current OpenGL context is a software rasterizer (Mesa llvmpipe / softpipe / swrast).

    There shadows cost 3-4x a frame (an extra depth pass per light), so the default leaves them out.
    """
    try:
        from OpenGL import GL

        name = (GL.glGetString(GL.GL_RENDERER) or b"").decode(errors="replace").lower()
    except Exception:  # no PyOpenGL, or a context it cannot query: assume hardware
        return False
    return any(word in name for word in ("llvmpipe", "softpipe", "swrast", "software"))


class _MiddleFrame:
    """Keeps at most ~STILL_POOL evenly spaced frames of a stream; :meth:`pick` returns the one nearest its middle."""

    def __init__(self, pool: int = STILL_POOL):
        self.pool, self.stride, self.count = pool, 1, 0
        self.kept: list[tuple[int, np.ndarray]] = []

    def add(self, frame: np.ndarray) -> None:
        if self.count % self.stride == 0:
            self.kept.append((self.count, frame.copy()))
            if len(self.kept) > self.pool:
                self.kept, self.stride = self.kept[::2], 2 * self.stride
        self.count += 1

    def pick(self) -> np.ndarray:
        middle = (self.count - 1) / 2.0
        return min(self.kept, key=lambda kf: abs(kf[0] - middle))[1]


def _load(run_or_path):
    from ccdp.runs.loading import TrainedRun, load_run

    return run_or_path if isinstance(run_or_path, TrainedRun) else load_run(run_or_path)


def roll_out_frames(run_or_path, sink: Callable[[np.ndarray], None], *, split: str = "test", seed: int = 0,
                    episode: int = 0, fps: int = 30, width: int = 480, height: int = 360,
                    camera: str | int | None = None, shadows: bool | None = None) -> dict:
    """Roll out episode ``episode`` of the ``split`` stream under ``seed``, handing each frame to ``sink``.

    The first frame and the final state are held HOLD_SECONDS each.

    Returns ``{"frames", "success", "attempts", "steps", "frame_every", "rollout"}`` (``frames``: rendered
    frames, without the held copies; ``rollout``: the TensorDict [1, steps] of ``env.rollout``).
    """
    from ccdp import keys
    from ccdp.evaluate.rollout import make_eval_env, policy_seed
    from ccdp.policy.assembly import build_policy
    from ccdp.tasks.base import SPLITS

    if split not in SPLITS or split == "demo":
        raise CCDPError(f"--split: must be 'test' or 'val', got {split!r}")
    if int(episode) < 0:
        raise CCDPError(f"--episode: must be >= 0, got {episode}")
    run = _load(run_or_path)
    recipe = run.recipe
    max_steps = recipe.plan.evaluation.max_steps
    env = make_eval_env(recipe, 1, seed=seed, split=split, first_episode=int(episode))
    base = env.base_env
    base.frame_every = base.frame_interval(fps)
    hold = max(1, round(HOLD_SECONDS * fps))
    started = [False]

    def held_sink(frame: np.ndarray) -> None:
        for _ in range(1 if started[0] else hold):  # the first frame is held
            sink(frame)
        started[0] = True

    renderer = None
    try:
        renderer = SceneRenderer(base, held_sink, width=width, height=height, camera=camera, shadows=shadows)
        policy = build_policy(run, seed=policy_seed(seed, split))
        base.frame_hook = renderer
        with torch.no_grad():
            td = env.reset()
            rollout = env.rollout(max_steps, policy, auto_reset=False, tensordict=td, break_when_any_done=True)
        base.frame_hook = None
        final = renderer.render()  # the state the episode ended in, held
        for _ in range(hold):
            sink(final)
    finally:
        base.frame_hook = None
        if renderer is not None:
            renderer.close()
        env.close()
    nxt = rollout["next"]
    return {"frames": renderer.frames, "success": bool(nxt[keys.SUCCESS][0, -1]),
            "attempts": int(nxt[keys.ATTEMPT][0, -1]), "steps": int(rollout.batch_size[-1]),
            "frame_every": int(base.frame_every), "rollout": rollout}


def _refuse_existing(out: Path, overwrite: bool) -> None:
    if out.exists() and not overwrite:
        raise CCDPError(f"{out}: already exists; pass --overwrite or choose another file")


@contextlib.contextmanager
def _atomic(out: Path, suffix: str):
    """A temporary path next to ``out`` (same suffix, so ffmpeg knows the format), renamed to ``out`` on success."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp{suffix}")
    try:
        yield tmp
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()


def record_episode(run_or_path, out: str | Path, *, split: str = "test", seed: int = 0, episode: int = 0,
                   fps: int = 30, width: int = 480, height: int = 360, camera: str | int | None = None,
                   overwrite: bool = False, still: str | Path | None = None, quality: float = 7,
                   shadows: bool | None = None) -> Path:
    """Record episode ``episode`` of a trained run's ``split`` evaluation (seed ``seed``) as an MP4 at ``out``.

    ``run_or_path``: a :class:`~ccdp.runs.loading.TrainedRun` or a run directory. ``camera``: a camera of the
    task's MJCF (default: its ``overview`` camera). ``still``: also write the middle frame there as a PNG.
    ``shadows``: None leaves them out under a software OpenGL (llvmpipe: 3-4x the cost of a frame).
    Width and height are rounded down to even numbers (H.264, yuv420p). Returns ``out``.
    """
    iio = _imageio()
    out = Path(out)
    _refuse_existing(out, overwrite)
    if still is not None:
        _refuse_existing(Path(still), overwrite)
    width, height = max(2, int(width) // 2 * 2), max(2, int(height) // 2 * 2)
    middle = _MiddleFrame()
    with writing(out), _atomic(out, ".mp4") as tmp:
        writer = iio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=quality,
                                macro_block_size=2, ffmpeg_log_level="error")
        try:
            def sink(frame: np.ndarray) -> None:
                writer.append_data(frame)
                middle.add(frame)

            roll_out_frames(run_or_path, sink, split=split, seed=seed, episode=episode, fps=fps,
                            width=width, height=height, camera=camera, shadows=shadows)
        finally:
            writer.close()
    if still is not None:
        _write_still(Path(still), middle.pick())
    return out


def save_still(run_or_path, out: str | Path, *, split: str = "test", seed: int = 0, episode: int = 0,
               fps: int = 30, width: int = 480, height: int = 360, camera: str | int | None = None,
               overwrite: bool = False, shadows: bool | None = None) -> Path:
    """The middle frame of the episode :func:`record_episode` would record, as a PNG at ``out`` (no ffmpeg needed).

    (``record_episode(..., still=PNG)`` writes the same still alongside a video in one roll-out.)
    """
    out = Path(out)
    _refuse_existing(out, overwrite)
    middle = _MiddleFrame()
    roll_out_frames(run_or_path, middle.add, split=split, seed=seed, episode=episode, fps=fps,
                    width=width, height=height, camera=camera, shadows=shadows)
    return _write_still(out, middle.pick())


def _write_still(out: Path, frame: np.ndarray) -> Path:
    from ccdp.tasks.render import write_png

    with _atomic(out, ".png") as tmp:
        write_png(tmp, frame)
    return out
