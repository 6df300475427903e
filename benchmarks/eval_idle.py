"""What idling a solved scene saves: one run's evaluation with each scene idling after its first episode (the
default) against every scene playing on until the collector has its frames, timed in this one run.

Both evaluations must give the same results (the metrics read each scene's first episode only); the script
checks that, then prints the two wall times and their ratio.

    python benchmarks/eval_idle.py RUN [--episodes 100] [--split test] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import torch


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", metavar="RUN", help="a trained run folder")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--split", default="test", choices=["val", "test"])
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    from ccdp.evaluate import rollout

    make = rollout.make_env
    seconds, results = {}, {}
    for mode in ("idle", "busy"):
        rollout.make_env = make if mode == "idle" else (lambda *a, episodes_per_scene=None, **k: make(*a, **k))
        start = time.perf_counter()
        results[mode] = rollout.evaluate(args.run, args.episodes, split=args.split, progress=False)
        seconds[mode] = time.perf_counter() - start
    rollout.make_env = make
    if results["idle"] != results["busy"]:
        raise SystemExit("error: the two evaluations differ")
    r = results["idle"]
    print(f"{r['task']} {r['method']}: success {r['success_rate']:.2f}, {r['mean_attempts']:.2f} of "
          f"{r['max_attempts']} attempts; evaluation {seconds['busy']:.1f} s with every scene playing on, "
          f"{seconds['idle']:.1f} s idling: {seconds['busy'] / seconds['idle']:.2f}x faster (same results)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
