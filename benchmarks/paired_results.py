"""Two results JSONs of the same scenarios, compared episode by episode (the paired difference).

Mean attempts are noisy per episode (BP: a standard deviation of about 9 presses), so the difference of two
methods' means over 100 episodes is inside ± 1.6 presses by chance; evaluated on the same scenarios, the
per-episode difference has a smaller spread. Prints each file's success (Wilson 95 % interval) and mean
attempts (± 1.96 standard errors), then the mean paired difference A − B of the attempts and of the
successes with their 95 % normal intervals (and the mean attempts of the successful episodes alone). A and B may each be a comma-separated list (e.g. three training
seeds), pooled in order: the i-th file of A is paired with the i-th of B.

    ccdp eval runs/ccdp_run --episodes 1000 --out a.json
    ccdp eval runs/dp_star_run --episodes 1000 --out b.json
    python benchmarks/paired_results.py a.json b.json
    python benchmarks/paired_results.py RUNS/ccdp/seed0/results.json,RUNS/ccdp/seed1/results.json \
        RUNS/dp_star/seed0/results.json,RUNS/dp_star/seed1/results.json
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
    parser.add_argument("a", help="results JSON(s) A (e.g. CCDP), comma-separated to pool several")
    parser.add_argument("b", help="results JSON(s) B (e.g. DP*), on the same scenarios, as many as A")
    args = parser.parse_args(argv)
    names = {"A": args.a.split(","), "B": args.b.split(",")}
    if len(names["A"]) != len(names["B"]):
        print(f"{args.b}: {len(names['B'])} file(s), A has {len(names['A'])}: pair them one to one", file=sys.stderr)
        return 2
    runs = {}
    for name in (*names["A"], *names["B"]):
        try:
            runs[name] = json.loads(open(name).read())
        except (OSError, json.JSONDecodeError) as err:
            print(f"{name}: cannot read a results JSON ({err})", file=sys.stderr)
            return 2
        missing = [k for k in ("task", "method", "split", "scenarios", "attempts", "successes") if k not in runs[name]]
        if missing:
            print(f"{name}: {missing[0]}: missing (not a results JSON of ccdp eval or ccdp run)", file=sys.stderr)
            return 2
    for name_a, name_b in zip(names["A"], names["B"]):
        a, b = runs[name_a], runs[name_b]
        if a.get("scenarios") != b.get("scenarios") or len(a["attempts"]) != len(b["attempts"]):
            print(f"{name_b}: scenarios: not the scenarios of {name_a} (evaluate both with the same --episodes, "
                  f"--seed and --split)", file=sys.stderr)
            return 2
    pooled = {side: {what: [float(v) for n in files for v in runs[n][what]] for what in ("attempts", "successes")}
              for side, files in names.items()}
    for side, files in names.items():
        first, succ = runs[files[0]], pooled[side]["successes"]
        low, high = wilson_interval(int(sum(succ)), len(succ))
        mean, half = mean_and_half_width(pooled[side]["attempts"])
        won = [x for x, s in zip(pooled[side]["attempts"], succ) if s]
        won_mean = f"{sum(won) / len(won):.2f}" if won else "—"
        print(f"{side}: {first['task']} {first['method']:8s} success {sum(succ) / len(succ):.3f} [{low:.3f}, "
              f"{high:.3f}]  attempts {mean:.2f} ± {half:.2f} (successful episodes {won_mean})  "
              f"({len(succ)} {first['split']} episodes, {len(files)} file(s))")
    for what in ("attempts", "successes"):
        diff = [x - y for x, y in zip(pooled["A"][what], pooled["B"][what])]
        mean, half = mean_and_half_width(diff)
        print(f"paired A − B, {what}: {mean:+.3f}, 95 % interval [{mean - half:+.3f}, {mean + half:+.3f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
