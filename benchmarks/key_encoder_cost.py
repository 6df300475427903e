"""What fitting a learned key feature's encoder costs: the run-wide normalizers of ``feature: learned`` (the key
encoder, then its scaled normalizer) beside those of the task's hand-given feature, fitted on the same
demonstrations in one run. The encoder is fitted once per training, before the experts.

    python benchmarks/key_encoder_cost.py --task object_packing [--episodes 150] [--threads 1]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from ccdp.config.load import load_recipe
from ccdp.demos.dataset import record_demos
from ccdp.runs.normalizers import Normalizers
from ccdp.tasks import task_info

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="object_packing")
    parser.add_argument("--episodes", type=int, default=150)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    learned = load_recipe(ROOT / "recipes" / args.task / "ccdp_learned.yaml", quick=True)
    hand = load_recipe(ROOT / "recipes" / args.task / "ccdp.yaml", quick=True)
    h = learned.horizon
    demos, _ = record_demos(args.task, args.episodes, seed=0, history=h.history, predict=h.predict,
                            execute=h.execute, progress=False)
    bounds = task_info(args.task).action_bounds
    seconds = {}
    for name, recipe in (("learned", learned), (hand.failures["feature"], hand)):
        start = time.perf_counter()
        Normalizers.fit(demos, recipe.failures["feature"], bounds, task=args.task,
                        encoder=recipe.failures.get("encoder"))
        seconds[name] = time.perf_counter() - start
    (a, ta), (b, tb) = seconds.items()
    print(f"{args.task} ({demos.batch_size[0]} demonstration rows): normalizers with the {a} feature {ta:.2f} s, "
          f"with the {b} feature {tb:.4f} s; ratio {ta / max(tb, 1e-9):.0f}x")


if __name__ == "__main__":
    main()
