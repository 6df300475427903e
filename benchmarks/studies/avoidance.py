"""Failure avoidance on reach2d: CCDP variants vs DP, DP* and the exact avoidance target.

For every training seed (``train.seed``; the demonstrations and the 100 evaluation
scenarios stay the same, so every method meets the same scenarios), the script trains

- DP (``recipes/reach2d/dp.yaml``) and DP* (``dp_star.yaml``),
- CCDP with separate experts (``ccdp.yaml``) and recovery data at δ_z ∈ {0.1, 0.3, 0.6}
  (the δ_z variants reuse the prior and state experts of the 0.3 run: only the recovery
  expert is retrained),
- CCDP with one shared network and condition dropout (``ccdp_shared.yaml``),
- the experimental NOT variant (``ccdp_not.yaml``: a recovery expert trained on close pairs,
  composed with ``op: not``),

and evaluates every variant with the real pipeline (TorchRL collector, FailureMemory,
``ccdp.evaluate.rollout.collect_episodes`` / ``episode_metrics``). Sampling-only settings —
``reduce`` (sum | mean), x0 clipping (on | off), the failure weight w_z — are varied at
evaluation on the same trained experts. The ceiling is the exact avoidance target
(``ccdp.evaluate.oracle.OraclePolicy``): an oracle policy that samples a demonstrated action
chunk uniformly and rejects it while it lies within δ_z of a recorded failure (rejection
sampling from the demonstrations minus the failed regions), run through the same env +
FailureMemory + collector.

Columns: success rate, mean attempts, repeat_failure_rate (attempts after ≥ 1 failure that
lie within δ_z = failures.delta_z of a recorded failure), off-support (share of sampled
chunks farther than ``--support-radius`` from every demonstrated chunk, Euclidean, in the
normalized action space [-1, 1]), diverged samples, and the recovery expert's hole_ratio
(share of its samples within δ_z of its conditioning failure relative to the prior's;
1 = no hole). δ_z everywhere: squared Euclidean distance between key features min-max
normalized to [-1, 1] by the demonstrations' range. The repeat measure uses the recipe's
``failures.delta_z`` (0.3) for every variant, whatever δ_z its recovery data used.

    OMP_NUM_THREADS=1 nice python benchmarks/studies/avoidance.py --seeds 0 1 --episodes 100 --out runs/av_bench

Trained runs are kept under ``--out`` and reused when the script is run again (delete the
folder to retrain).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import shutil
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.demos.dataset import load_demos, record_demos, save_demos
from ccdp.evaluate.rollout import collect_episodes, make_eval_env, policy_seed
from ccdp.evaluate.metrics import episode_metrics
from ccdp.evaluate.oracle import OraclePolicy
from ccdp.policy.assembly import build_policy
from ccdp.runs.loading import load_run
from ccdp.util.files import write_json
from ccdp.config.load import load_recipe
from ccdp.tasks import task_info
from ccdp.runs.normalizers import Normalizers
from ccdp.train.loop import train_run

RECIPES = Path(__file__).resolve().parents[2] / "recipes" / "reach2d"


# ----------------------------------------------------------------- variants
@dataclasses.dataclass(frozen=True)
class Training:
    """One trained run: a recipe, its --set overrides, and the run whose prior/state experts it reuses."""

    name: str
    recipe: str
    overrides: tuple[str, ...] = ()
    reuse: str | None = None
    reuse_experts: tuple[str, ...] = ("prior", "state")


@dataclasses.dataclass(frozen=True)
class Variant:
    """One evaluated row: a trained run plus sampling-time settings (None = as the recipe says)."""

    name: str
    training: str | None  # None: the oracle
    weight: float | None = None
    reduce: str | None = None
    clip_x0: float | None | str = "recipe"  # "recipe", a float, or None (off)
    note: str = ""


TRAININGS = [
    Training("dp", "dp.yaml"),
    Training("dp_star", "dp_star.yaml"),
    Training("sep_d0.3", "ccdp.yaml", ("experts.recovery.data.delta_z=0.3",)),
    Training("sep_d0.1", "ccdp.yaml", ("experts.recovery.data.delta_z=0.1",), reuse="sep_d0.3"),
    Training("sep_d0.6", "ccdp.yaml", ("experts.recovery.data.delta_z=0.6",), reuse="sep_d0.3"),
    Training("shared", "ccdp_shared.yaml"),
    Training("not", "ccdp_not.yaml", reuse="sep_d0.3"),
]

VARIANTS = [
    Variant("DP", "dp"),
    Variant("DP*", "dp_star"),
    Variant("CCDP separate", "sep_d0.3", weight=1.0, reduce="sum", clip_x0=1.0),
    Variant("separate · mean", "sep_d0.3", weight=1.0, reduce="mean", clip_x0=1.0),
    Variant("separate · clip off", "sep_d0.3", weight=1.0, reduce="sum", clip_x0=None),
    Variant("separate · w_z 0.5", "sep_d0.3", weight=0.5, reduce="sum", clip_x0=1.0),
    Variant("separate · w_z 2", "sep_d0.3", weight=2.0, reduce="sum", clip_x0=1.0),
    Variant("separate · δ_z 0.1", "sep_d0.1", weight=1.0, reduce="sum", clip_x0=1.0),
    Variant("separate · δ_z 0.6", "sep_d0.6", weight=1.0, reduce="sum", clip_x0=1.0),
    Variant("CCDP shared", "shared", weight=1.0, reduce="sum", clip_x0=1.0),
    Variant("shared · mean", "shared", weight=1.0, reduce="mean", clip_x0=1.0),
    Variant("shared · clip off", "shared", weight=1.0, reduce="sum", clip_x0=None),
    Variant("CCDP NOT (exp.)", "not", weight=1.0, reduce="sum", clip_x0=1.0),
    Variant("oracle (target)", None),
]


# ----------------------------------------------------------------- training
def train_one(training: Training, seed: int, out: Path, demos: TensorDict, extra: list[str], quick: bool) -> Path:
    """Train (or reuse) the run ``out/<name>_s<seed>``; returns its directory."""
    run = out / f"{training.name}_s{seed}"
    if (run / "TRAINED").exists():
        return run
    shutil.rmtree(run, ignore_errors=True)
    run.mkdir(parents=True)
    overrides = [*training.overrides, f"train.seed={seed}", *extra]
    recipe = load_recipe(RECIPES / training.recipe, overrides=overrides, quick=quick)
    if training.reuse:  # start from the shared prior/state experts: only the rest is trained
        source = out / f"{training.reuse}_s{seed}"
        (run / "experts").mkdir()
        shutil.copy(source / "normalizers.pt", run / "normalizers.pt")
        for name in training.reuse_experts:
            shutil.copy(source / "experts" / f"{name}.pt", run / "experts" / f"{name}.pt")
    start = time.process_time()
    train_run(recipe, run, demos, resume=bool(training.reuse), progress=False)
    (run / "train_cpu_s.txt").write_text(f"{time.process_time() - start:.1f}\n")
    return run


# ----------------------------------------------------------------- metrics
def attempt_records(batch: TensorDict, normalizers: Normalizers, demo_chunks: torch.Tensor, delta_z: float,
                    radius: float) -> dict[str, torch.Tensor]:
    """Per attempt of the first episode of each env: failures recorded before it, near a failure, off support."""
    B, T = batch.batch_size
    nxt = batch["next"]
    done = nxt["done"].reshape(B, T)
    first_done = torch.where(done.any(1), done.float().argmax(1), torch.full((B,), T - 1))
    in_episode = torch.arange(T).expand(B, T) <= first_done.unsqueeze(1)
    attempt = nxt[keys.ATTEMPT].reshape(B, T)
    previous = torch.cat([torch.zeros(B, 1, dtype=attempt.dtype), attempt[:, :-1]], dim=1)
    is_attempt = in_episode & (attempt > previous)
    diverged = batch[keys.DIVERGED].reshape(B, T)
    failed = is_attempt & nxt[keys.FAILURE].reshape(B, T) & ~diverged
    chunk = batch[keys.ACTION_CHUNK]  # [B, T, L, d_a]
    z = normalizers.key_feature.normalize(chunk.flatten(-2))
    recorded = torch.tril(torch.ones(T, T, dtype=torch.bool), diagonal=-1) & failed.unsqueeze(1)  # [B, j, i]
    near = ((torch.cdist(z, z).square() < delta_z) & recorded).any(-1)
    a = normalizers.action.normalize(chunk).flatten(-2).reshape(B * T, -1)
    reference = normalizers.action.normalize(demo_chunks).flatten(1)
    off = (torch.cdist(a, reference).min(1).values > radius).reshape(B, T)
    keep = is_attempt
    return {"n_before": recorded.sum(-1)[keep], "near": near[keep], "off": off[keep], "diverged": diverged[keep]}


def evaluate_variant(variant: Variant, run: Path | None, oracle_run: Path, episodes: int, seed: int,
                     demos: TensorDict, radius: float, split: str = "val") -> dict:
    """One seeded evaluation of episodes 0 … ``episodes``-1 of ``split`` (one batch, the streams of ``ccdp eval``)."""
    reference = load_run(oracle_run)  # the env settings, the normalizers and the one δ_z of the repeat measure
    measure = reference.recipe
    delta_z = float(measure.failures["delta_z"])
    chunk_seed = policy_seed(seed, split)
    trained = load_run(run) if run is not None else None
    recipe = trained.recipe if trained is not None else measure
    env = make_eval_env(recipe, episodes, seed=seed, split=split)
    if trained is None:
        normalizers = reference.normalizers
        policy = OraclePolicy(demos[keys.ACTION_CHUNK], normalizers.key_feature, delta_z,
                              execute=recipe.horizon.execute, seed=chunk_seed)
    else:
        apply_sampling(trained, variant)
        normalizers = trained.normalizers
        policy = build_policy(trained, seed=chunk_seed)
    info = task_info(recipe.task)
    max_steps = int(recipe.eval["max_attempts"]) * int(getattr(info.cls, "chunks_per_attempt", 1))
    start = time.process_time()
    batch = collect_episodes(env, policy, max_steps)
    cpu = time.process_time() - start
    env.close()
    recipe.cfg["failures"]["delta_z"] = delta_z
    per_episode = episode_metrics(batch, delta_z, normalizers.key_feature, "action")
    m = {k: v.sum() for k, v in per_episode.items()} | {k: per_episode[k] for k in ("success", "attempts")}
    rec = attempt_records(batch, normalizers, demos[keys.ACTION_CHUNK], delta_z, radius)
    after = rec["n_before"] > 0
    assert int(m["repeats"]) == int((rec["near"] & after).sum()), "repeat counts disagree"
    by_n = {}
    for n in range(int(recipe.eval["max_attempts"])):
        sel = rec["n_before"] == n
        by_n[n] = {"attempts": int(sel.sum()), "near": int((rec["near"] & sel).sum()),
                   "off": int((rec["off"] & sel).sum())}
    hole = None
    if run is not None:
        for path in sorted((run / "recovery").glob("*.json")) if (run / "recovery").exists() else []:
            hole = json.loads(path.read_text()).get("check", {}).get("hole_ratio")
    return {
        "variant": variant.name, "run": str(run) if run else "oracle", "seed": seed,
        "success_rate": float(m["success"].float().mean()), "mean_attempts": float(m["attempts"].float().mean()),
        "repeat_failure_rate": int(m["repeats"]) / max(int(m["after_failure"]), 1),
        "off_support": float(rec["off"].float().mean()), "diverged_samples": int(m["diverged"]),
        "hole_ratio": hole, "by_failures": by_n, "eval_cpu_s": cpu,
        "oracle_fallbacks": getattr(policy, "fallbacks", None),
        "settings": settings_of(recipe if trained is not None else None),
    }


def apply_sampling(run, variant: Variant) -> None:
    """Set the foreach term's weight / reduce and the sampler's x0 clipping of a loaded run."""
    cfg = run.recipe.cfg
    if variant.clip_x0 != "recipe":
        cfg["sampler"] = {**cfg["sampler"], "clip_x0": variant.clip_x0}
    graph = copy.deepcopy(cfg["graph"])
    for term in graph.get("terms", []) if isinstance(graph, dict) else []:
        if isinstance(term, dict) and term.get("foreach"):
            if variant.weight is not None:
                term["weight"] = variant.weight
            if variant.reduce is not None:
                term["reduce"] = variant.reduce
    cfg["graph"] = graph


def settings_of(recipe) -> dict:
    if recipe is None:
        return {}
    terms = [t for t in recipe.graph.get("terms", []) if isinstance(t, dict) and t.get("foreach")] \
        if isinstance(recipe.graph, dict) else []
    sources = [s for spec in recipe.experts.values() if "data" in spec
               for s in (spec["data"] if isinstance(spec["data"], list) else [spec["data"]])
               if s["source"] == "recovery"]
    return {"weight": terms[0].get("weight", 1.0) if terms else None,
            "reduce": terms[0].get("reduce", "sum") if terms else None,
            "clip_x0": recipe.sampler.get("clip_x0"),
            "delta_z": sources[0]["delta_z"] if sources else None,
            "op": terms[0].get("op", "and") if terms else None}


# ----------------------------------------------------------------- tables
def mean_spread(values: list[float]) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{statistics.mean(values):.2f} ± {(max(values) - min(values)) / 2:.2f}"


def print_tables(results: list[dict], seeds: list[int]) -> str:
    lines = []
    names = list(dict.fromkeys(r["variant"] for r in results))
    lines.append(f"| method | success | attempts | repeat | off-support | diverged | hole_ratio | per seed success |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for name in names:
        rows = [r for r in results if r["variant"] == name]
        per_seed = " ".join(f"{r['success_rate']:.2f}" for r in rows)
        lines.append(f"| {name} "
                     f"| {mean_spread([r['success_rate'] for r in rows])} "
                     f"| {mean_spread([r['mean_attempts'] for r in rows])} "
                     f"| {mean_spread([r['repeat_failure_rate'] for r in rows])} "
                     f"| {mean_spread([r['off_support'] for r in rows])} "
                     f"| {sum(r['diverged_samples'] for r in rows)} "
                     f"| {mean_spread([r['hole_ratio'] for r in rows])} | {per_seed} |")
    lines.append("")
    lines.append("Per number of recorded failures N before the attempt (pooled over seeds): "
                 "share of attempts within δ_z of a recorded failure / share off the demo support")
    budget = max(int(k) for r in results for k in r["by_failures"]) + 1
    lines.append("| method | " + " | ".join(f"N={n}: near / off" for n in range(budget)) + " |")
    lines.append("|---|" + "---|" * budget)
    for name in names:
        rows = [r for r in results if r["variant"] == name]
        cells = []
        for n in range(budget):
            att = sum(r["by_failures"][n]["attempts"] for r in rows)
            near = sum(r["by_failures"][n]["near"] for r in rows)
            off = sum(r["by_failures"][n]["off"] for r in rows)
            cells.append(f"{near / max(att, 1):.2f} / {off / max(att, 1):.2f} ({att})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    text = "\n".join(lines)
    print(text)
    return text


# ----------------------------------------------------------------- main
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds (train.seed)")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation scenarios per seed")
    parser.add_argument("--eval-seed", type=int, default=0, help="the evaluation seed (same scenarios for all)")
    parser.add_argument("--split", choices=["val", "test"], default="val",
                        help="scenario split (default val: a sweep chooses settings, so it never looks at test)")
    parser.add_argument("--demo-episodes", type=int, default=None, help="default: the ccdp recipe's demos.episodes")
    parser.add_argument("--demo-seed", type=int, default=0)
    parser.add_argument("--out", default="runs/av_bench", help="folder for demos, trained runs and results")
    parser.add_argument("--variants", nargs="+", default=None,
                        help="evaluate only these rows (names as printed, e.g. DP 'CCDP separate' 'separate · mean')")
    parser.add_argument("--set", nargs="*", default=[], help="extra --set overrides for every training")
    parser.add_argument("--quick", action="store_true", help="merge the recipes' quick sections")
    parser.add_argument("--support-radius", type=float, default=0.1,
                        help="off-support: farther than this from every demo chunk (normalized units)")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    base = load_recipe(RECIPES / "ccdp.yaml", quick=args.quick)
    demo_dir = out / "demos"
    if not (demo_dir / "meta.json").exists():
        h = base.horizon
        episodes = args.demo_episodes or int(base.demos["episodes"])
        data, meta = record_demos(base.task, episodes, args.demo_seed, history=h.history, predict=h.predict,
                                  execute=h.execute, progress=False)
        save_demos(data, meta, demo_dir)
    demos, _ = load_demos(demo_dir, horizon=base.horizon.as_dict(), task=base.task)

    variants = [v for v in VARIANTS if args.variants is None or v.name in args.variants]
    needed = {v.training for v in variants if v.training}
    needed |= {t.reuse for t in TRAININGS if t.name in needed and t.reuse}
    results = []
    for seed in args.seeds:
        runs = {}
        for training in TRAININGS:
            if training.name in needed:
                t0 = time.time()
                runs[training.name] = train_one(training, seed, out, demos, list(args.set), args.quick)
                print(f"seed {seed}: trained {training.name} ({time.time() - t0:.0f} s)", flush=True)
        oracle_run = runs.get("sep_d0.3") or next(iter(runs.values()))
        for variant in variants:
            r = evaluate_variant(variant, runs.get(variant.training), oracle_run, args.episodes, args.eval_seed,
                                 demos, args.support_radius, split=args.split)
            r["train_seed"] = seed
            results.append(r)
            print(f"seed {seed}: {variant.name:<20} success {r['success_rate']:.2f} "
                  f"repeat {r['repeat_failure_rate']:.2f} off {r['off_support']:.2f} "
                  f"({r['eval_cpu_s']:.1f} s)", flush=True)
    write_json({"args": vars(args), "results": results}, out / "avoidance.json")
    print(f"\nreach2d, {args.episodes} scenarios (eval seed {args.eval_seed}), training seeds {args.seeds}; "
          "mean ± half-range over seeds")
    text = print_tables(results, args.seeds)
    (out / "avoidance.md").write_text(text + "\n")
    print(f"-> {out / 'avoidance.json'}, {out / 'avoidance.md'}")


if __name__ == "__main__":
    main()
