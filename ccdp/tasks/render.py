"""Pictures of a task's scene (headless: MUJOCO_GL=egl), written as PNG without extra dependencies."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from ccdp.tasks.demonstrator import ScriptedDemonstrator
from ccdp.tasks.registry import make_env, task_class


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an [H, W, 3] uint8 image as a PNG file."""
    from ccdp.util.files import atomic_write

    path = Path(path)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[row].astype(np.uint8).tobytes() for row in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    return atomic_write(path, lambda tmp: tmp.write_bytes(png))


def render_scene(task: str, out: str | Path, *, seed: int = 0, after_demo: bool = False,
                 camera: str = "overview", width: int = 640, height: int = 480) -> Path:
    """Render scenario ``seed`` of ``task`` at reset, or after one demonstrator chunk (``after_demo``)."""
    env = make_env(task, batch_size=1, seed=seed, **(task_class(task).demo_args if after_demo else {}))
    td = env.reset()
    if after_demo:
        env.step(ScriptedDemonstrator(env)(td))
    names = [env.models[0].camera(i).name for i in range(env.models[0].ncam)]
    cam = camera if camera in names else (names[0] if names else -1)
    return write_png(out, env.render(0, width=width, height=height, camera=cam))


def cli_render(args) -> int:
    out = render_scene(args.task, args.out, seed=args.seed, after_demo=args.after_demo)
    print(f"{args.task} (seed {args.seed}{', after one demonstration chunk' if args.after_demo else ''}) -> {out}")
    return 0
