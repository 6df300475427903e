"""Success against denoising steps: a trained run evaluated under other samplers, nothing retrained.

For every run folder given (``RUN`` as written by ``ccdp run`` or ``ccdp reproduce``) and every sampler of the
sweep, this evaluates the run on ``--split`` (val by default: the split choices are made on) and prints the
success rate with its Wilson 95 % interval, the mean attempts, the ε̂ evaluations per attempt and the
evaluation's wall seconds, all measured in this one run, with the run's own sampler first as the reference and
each row's wall-time ratio to it. Samplers: ``ddpm`` (the 100-step ancestral sampler), ``dpm:N`` (DPM-Solver++(2M),
N steps), ``sde:N`` (its stochastic variant), ``ddim:N`` (η = 0), ``ddim1:N`` (η = 1), ``euler:N`` and ``heun:N``
(the straight path's ODE; Heun: 2N − 1 evaluations).

    python benchmarks/sampler_steps.py runs/quick/button_pressing/ccdp/seed0 [RUN …] \\
        [--samplers dpm:1,dpm:2,dpm:4,dpm:8,dpm:16,ddpm] [--split val] [--episodes 100] [--json OUT.json]

Runs ``…/METHOD/seedK`` of several training seeds are also summarized per method and sampler: the success's mean
± standard deviation over the seeds, the Wilson 95 % interval of all their episodes pooled, and the mean ε̂
evaluations per attempt and wall seconds. ``--summarize OUT.json …`` prints that summary from earlier ``--json``
files without evaluating anything.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

SPECS = {
    "ddpm": lambda n: "{type: ddpm}",
    "dpm": lambda n: f"{{type: dpm_solver, steps: {n}, order: {min(2, n)}}}",
    "sde": lambda n: f"{{type: dpm_solver, steps: {n}, order: {min(2, n)}, sde: true}}",
    "ddim": lambda n: f"{{type: ddim, steps: {n}}}",
    "ddim1": lambda n: f"{{type: ddim, steps: {n}, eta: 1.0}}",
    "euler": lambda n: f"{{type: euler, steps: {n}}}",
    "heun": lambda n: f"{{type: heun, steps: {n}}}",
}


def sampler_override(name: str) -> list[str]:
    """``dpm:8`` -> the recipe overrides ``sampler=null`` (the run's sampler options dropped, e.g. DDIM's eta),
    then ``sampler={type: dpm_solver, steps: 8, order: 2}``."""
    kind, _, steps = name.partition(":")
    if kind not in SPECS or (kind != "ddpm" and not steps.isdigit()):
        raise SystemExit(f"error: --samplers: unknown sampler {name!r} (ddpm, dpm:N, sde:N, ddim:N, ddim1:N, euler:N, "
                         "heun:N)")
    return ["sampler=null", f"sampler={SPECS[kind](int(steps) if steps else 0)}"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="*", metavar="RUN", help="trained run folders")
    parser.add_argument("--samplers", default="dpm:1,dpm:2,dpm:4,dpm:8,dpm:16,ddpm")
    parser.add_argument("--split", default="val", choices=["val", "test"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="scenario seed")
    parser.add_argument("--json", help="also write every row here")
    parser.add_argument("--summarize", nargs="+", metavar="JSON", help="only summarize these --json files")
    args = parser.parse_args(argv)
    if not args.runs and not args.summarize:
        parser.error("give RUN folders to evaluate, or --summarize JSON files")
    if args.summarize:
        rows = [row for path in args.summarize for row in json.load(open(path))]
        summarize(rows)
        return 0
    from ccdp.evaluate.rollout import evaluate
    from ccdp.evaluate.settings import with_sampling_overrides
    from ccdp.runs.loading import load_run

    names = ["(recipe)"] + [n for n in args.samplers.split(",") if n]
    overrides = {n: [] if n == "(recipe)" else sampler_override(n) for n in names}
    rows = []
    print(f"{'run':<48}{'sampler':<10}{'success':>8}{'95 % CI':>14}{'attempts':>9}{'ε̂/att':>8}{'wall s':>8}{'×':>6}")
    for path in args.runs:
        base = None
        for name in names:
            run = with_sampling_overrides(load_run(path), overrides[name])
            start = time.perf_counter()
            result = evaluate(run, args.episodes, seed=args.seed, split=args.split, progress=False)
            wall = time.perf_counter() - start
            base = wall if base is None else base
            lo, hi = result["success_ci95"]
            row = {"run": str(path), "sampler": name, "success": result["success_rate"], "ci95": [lo, hi],
                   "mean_attempts": result["mean_attempts"], "evaluations_per_attempt":
                   result["denoiser_evaluations_per_attempt"], "wall_s": wall, "split": args.split,
                   "episodes": args.episodes, "successes": result["successes"]}
            rows.append(row)
            print(f"{str(path)[-47:]:<48}{name:<10}{row['success']:>8.2f}{f'[{lo:.2f}, {hi:.2f}]':>14}"
                  f"{row['mean_attempts']:>9.2f}{row['evaluations_per_attempt']:>8.0f}{wall:>8.1f}"
                  f"{wall / base:>6.2f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    summarize(rows)
    return 0


def summarize(rows: list[dict]) -> None:
    """Per (run's method folder, sampler) over its seed folders: mean ± std, pooled Wilson interval, cost."""
    from ccdp.evaluate.metrics import wilson_interval

    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        path = Path(row["run"])
        method = path.parent if path.name.startswith("seed") else path
        groups.setdefault((str(method), row["sampler"], row["split"]), []).append(row)
    if all(len(g) < 2 for g in groups.values()):
        return
    print(f"\n{'method (seeds pooled)':<44}{'sampler':<10}{'split':<6}{'seeds':>6}{'success':>14}{'95 % CI':>14}"
          f"{'ε̂/att':>8}{'wall s':>8}")
    for (method, sampler, split), group in groups.items():
        rates = [100 * r["success"] for r in group]
        spread = statistics.stdev(rates) if len(rates) > 1 else 0.0
        lo, hi = wilson_interval(sum(sum(map(bool, r["successes"])) for r in group), sum(r["episodes"] for r in group))
        print(f"{method[-43:]:<44}{sampler:<10}{split:<6}{len(group):>6}"
              f"{f'{statistics.mean(rates):.0f} ± {spread:.0f}':>14}{f'[{100 * lo:.0f}, {100 * hi:.0f}]':>14}"
              f"{statistics.mean(r['evaluations_per_attempt'] for r in group):>8.0f}"
              f"{statistics.mean(r['wall_s'] for r in group):>8.1f}")


if __name__ == "__main__":
    torch.set_num_threads(1)
    raise SystemExit(main())
