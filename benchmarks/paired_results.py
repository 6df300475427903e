"""Two results JSONs of the same scenarios, compared episode by episode (the paired difference).

Mean attempts are noisy per episode (BP: a standard deviation of about 9 presses), so the difference of two
methods' means over 100 episodes is inside ± 1.6 presses by chance; evaluated on the same scenarios, the
per-episode difference has a smaller spread. Prints each file's success (Wilson 95 % interval) and mean
attempts (± 1.96 standard errors), then the mean paired difference A − B of the attempts and of the
successes with their 95 % normal intervals.

    ccdp eval runs/ccdp_run --episodes 1000 --out a.json
    ccdp eval runs/dp_star_run --episodes 1000 --out b.json
    python benchmarks/paired_results.py a.json b.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from ccdp.evaluation import wilson_interval

Z = 1.959964


def mean_and_half_width(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    var = sum((v - mean) ** 2 for v in values) / max(n - 1, 1)
    return mean, Z * math.sqrt(var / n)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("a", help="results JSON A (e.g. CCDP)")
    parser.add_argument("b", help="results JSON B (e.g. DP*), on the same scenarios")
    args = parser.parse_args(argv)
    runs = {}
    for name in (args.a, args.b):
        try:
            runs[name] = json.loads(open(name).read())
        except (OSError, json.JSONDecodeError) as err:
            print(f"{name}: cannot read a results JSON ({err})", file=sys.stderr)
            return 2
    a, b = runs[args.a], runs[args.b]
    if a.get("scenarios") != b.get("scenarios") or len(a["attempts"]) != len(b["attempts"]):
        print(f"{args.b}: scenarios: not the scenarios of {args.a} (evaluate both with the same --episodes, "
              f"--seed and --split)", file=sys.stderr)
        return 2
    for name, run in runs.items():
        succ = [float(s) for s in run["successes"]]
        low, high = wilson_interval(int(sum(succ)), len(succ))
        mean, half = mean_and_half_width([float(x) for x in run["attempts"]])
        print(f"{run['task']} {run['method']:8s} success {sum(succ) / len(succ):.3f} [{low:.3f}, {high:.3f}]  "
              f"attempts {mean:.2f} ± {half:.2f}  ({len(succ)} {run['split']} episodes)  {name}")
    for what in ("attempts", "successes"):
        diff = [float(x) - float(y) for x, y in zip(a[what], b[what])]
        mean, half = mean_and_half_width(diff)
        print(f"paired A − B, {what}: {mean:+.3f}, 95 % interval [{mean - half:+.3f}, {mean + half:+.3f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
