"""Render the README's scene grid (all six tasks): python docs/render_scenes.py [--out docs/scenes.png]."""

import argparse

import numpy as np

from ccdp.tasks import make_env, task_class
from ccdp.tasks.demonstrator import ScriptedDemonstrator
from ccdp.tasks.render import write_png

SCENES = (("reach2d", 1, False, "top"), ("button_pressing", 0, False, "overview"), ("door_opening", 0, True, "overview"),
          ("object_manipulation", 0, False, "overview"), ("object_packing", 0, True, "overview"),
          ("bartender", 0, True, "overview"))
COLUMNS = 3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/scenes.png")
    parser.add_argument("--width", type=int, default=360)
    args = parser.parse_args()
    height = args.width * 3 // 4
    tiles = []
    for task, seed, after_demo, camera in SCENES:
        env = make_env(task, batch_size=1, seed=seed, **(task_class(task).demo_args if after_demo else {}))
        td = env.reset()
        if after_demo:
            env.step(ScriptedDemonstrator(env)(td))
        tiles.append(env.render(0, width=args.width, height=height, camera=camera))
    gap = np.full((height, 6, 3), 255, dtype=np.uint8)
    rows = []
    for r in range(0, len(tiles), COLUMNS):
        row = [x for tile in tiles[r:r + COLUMNS] for x in (tile, gap)][:-1]
        rows.append(np.concatenate(row, axis=1))
    band = np.full((6, rows[0].shape[1], 3), 255, dtype=np.uint8)
    grid = np.concatenate([x for row in rows for x in (row, band)][:-1], axis=0)
    print(f"-> {write_png(args.out, grid)}")


if __name__ == "__main__":
    main()
