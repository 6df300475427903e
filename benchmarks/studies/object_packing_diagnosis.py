"""Object packing diagnosis: which part of CCDP fails on OP, measured part by part.

    python benchmarks/studies/object_packing_diagnosis.py RUN [--samples 300] [--episodes 20] [--split val]

RUN is a trained OP run (any method; the ``holes`` part needs a CCDP run with a recovery expert).
Parts (each printed as a table; proportions with their Wilson 95 % interval):

- ``replay``: the privileged demonstrator's own chunks through the env, 12 cubes, ``--episodes``
  episodes of the split: packing success must be 1.00 (the action space and physics are right).
- ``geometry``: the key-feature space of the run (its key-feature normalizer, the recipe's δ_z).
  z^f_b is the *physical* final state of a cube placed into full basket b (four real drops, then a
  fifth). ``covers`` = share of the demonstrations' final states in basket b within δ_z of z^f_b
  (1.0: a hole around the failure covers the basket; 0: the hole misses every demonstrated
  placement into it). ``same-far`` = share of pairs of demonstrations into the *same* basket whose
  final states are farther apart than δ_z: the synthesis keeps such pairs as "recoveries", i.e.
  it teaches the recovery expert to go back into the basket that failed.
- ``holes``: at val observations, share of sampled chunks whose release point lies over basket b
  (``over_shaft`` of the last waypoint), for: the run's graph with no failure (DP-like), the
  recovery expert alone given z^f_b, and the composed graph with failures {b} and {b, b'},
  once with the recipe's reduce and once with the other (``sum`` / ``mean``). A working hole puts
  ~0 on the failed baskets.
- ``release``: where the run's graph with no failure releases its cubes: the distance of the chunk's last
  waypoint to the nearest basket centre (inside a shaft / within 7 cm / beyond 10 cm), under the recipe's own sampler, DDPM at
  sampling temperatures 1, 0.7, 0.5 (the added noise scaled) and DDIM with η = 0, and how far the distant
  ones lie from the points halfway between two neighbouring baskets (mode interpolation lies there).
- ``reduce``: the run evaluated (``ccdp.evaluate.rollout.evaluate``, ``--episodes`` episodes of the split)
  with its recovery term's ``reduce: sum`` and ``reduce: mean`` (the authors' choice is
  mean), the same trained experts: success, implicit objective, mean attempts.
- ``exact``: the run's sampler with the *exact* denoiser of the demonstrated chunks (an equal-weight
  Gaussian mixture over them, σ = 0.005, :mod:`ccdp.diffusion.exact`): the shares over the baskets that a
  perfectly learned prior would give; the gap to ``holes``' "no failure" row is the networks' own.
- ``rollout``: the run's own policy on ``--episodes`` split episodes, through the env with the
  recipe's FailureMemory; counts the failures by physical verdict (``above_rim`` = a full basket,
  ``off_basket`` / stuck in a mouth = motor) and checks the memory: the number of recorded
  failures before each attempt equals the failures so far in the episode (across sub-goals).

Measured (2026-12-15, quick CCDP of ``ccdp reproduce --quick --tasks object_packing --train-seeds 0
--out runs/op_final``, ``--samples 150 --episodes 10``): replay 1.00; geometry covers 1.00 / same-far
0.00 for every basket (with the former 3-D final state: covers 0.00, same-far 0.68 / 0.53 / 0.25);
holes: every recovery term keeps ≤ 0.03 on its failed basket(s), sum and mean alike (the former run:
0.13-0.21, no hole); but with no failure the composed sampler releases 0.59 / 0.00 / 0.02 of its chunks
over baskets 0 / 1 / 2 and 0.39 over none (demonstrated 0.6 / 0.3 / 0.1), and with basket 0 avoided
0.73-0.83 over none; rollout: 0.82 of the attempts end off every basket, memory check 1.00. So the
failing part is the learned prior / state experts' motor precision on the two less demonstrated baskets
(a sampler with the exact denoiser of the demonstrated chunks reproduces 0.60 / 0.34 / 0.06 and nothing
between the baskets), not the recovery holes, the composition weights or the memory.
"""

from __future__ import annotations

import argparse
import copy
import itertools

import numpy as np
import torch
from tensordict import TensorDict

import ccdp.tasks.object_packing as op
from ccdp import keys
from ccdp.composers import compose
from ccdp.diffusion import build_sampler, build_schedule
from ccdp.diffusion.ddpm import DDPMSampler
from ccdp.diffusion.exact import ComposedMixtureEps
from ccdp.evaluate.rollout import evaluate, make_eval_env
from ccdp.evaluate.metrics import wilson_interval
from ccdp.config.load import load_recipe
from ccdp.runs.loading import TrainedRun, load_run
from ccdp.policy.assembly import build_policy
from ccdp.tasks.demonstrator import ScriptedDemonstrator
from ccdp.demos.dataset import load_demos


def ci(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n) or (0.0, 0.0)
    return f"{k / max(n, 1):.2f} [{lo:.2f}, {hi:.2f}]"


def replay(split: str, episodes: int) -> None:
    env = op.ObjectPacking(batch_size=episodes, seed=0, split=split)
    td = env.reset()
    demo = ScriptedDemonstrator(env)
    for _ in range(op.NUM_OBJECTS):
        td = env.step(demo(td))["next"]
    ok = int(td[keys.SUCCESS].sum())
    print(f"replay  demonstrator chunks, 12 cubes, {split}: success {ci(ok, episodes)}")


def full_basket_failures() -> np.ndarray:
    """z^f_b [3, d_f]: the final state of a cube placed into full basket b, from real drops."""
    env = op.ObjectPacking(batch_size=op.NUM_BASKETS, seed=0, split="val")
    env.reset()
    finals = []
    for b in range(op.NUM_BASKETS):
        for _ in range(op.CAPACITY + 1):
            spot = env.object_position(b, int(env.current[b]))
            env.execute(b, op.place_trajectory(spot, op.BASKETS[b], op.DEMO_RELEASE[1], env.predict_len))
        assert env.last[b].verdict == "above_rim"
        finals.append(env.outcome(b).final_state)
    return np.stack(finals)


def geometry(run, demos, z_fail: np.ndarray) -> None:
    norm = run.normalizers.key_feature
    delta_z = float(run.recipe.failures["delta_z"])
    finals, modes = demos[keys.FINAL_STATE], demos[keys.MODE].reshape(-1)
    z_demo = norm.normalize(finals)
    z_f = norm.normalize(torch.as_tensor(z_fail, dtype=torch.float32))
    print(f"geometry  key feature {run.recipe.failures['feature']} (dim {z_demo.shape[-1]}), delta_z {delta_z}")
    print("  basket | z^f (env units)            | z^f normalized        | covers            | same-far")
    for b in range(op.NUM_BASKETS):
        inside = z_demo[modes == b]
        d = (inside - z_f[b]).square().sum(-1)
        pair = (inside.unsqueeze(0) - inside.unsqueeze(1)).square().sum(-1)
        far = int((pair > delta_z).sum()) // 2
        pairs = len(inside) * (len(inside) - 1) // 2
        print(f"  {b}      | {np.round(z_fail[b], 3)!s:26} | {np.round(z_f[b].numpy(), 2)!s:21} | "
              f"{ci(int((d < delta_z).sum()), len(inside)):17} | {ci(far, pairs)}")


def basket_shares(chunks: torch.Tensor) -> np.ndarray:
    """[n, L, 3] -> share of chunks released over each basket, and over none: [4]."""
    over = np.stack([op.over_shaft(c[-1].numpy()) for c in chunks])  # [n, 3]
    return np.r_[over.mean(0), 1.0 - over.any(1).mean()]


def sample(policy, eps, obs: torch.Tensor, failures: list[int], z_fail: np.ndarray, max_failures: int,
           generator: torch.Generator) -> torch.Tensor:
    n = obs.shape[0]
    td = TensorDict({keys.OBSERVATION: obs}, batch_size=[n])
    features = torch.zeros(n, max_failures, z_fail.shape[-1])
    mask = torch.zeros(n, max_failures, dtype=torch.bool)
    for slot, b in enumerate(failures):
        features[:, slot] = torch.as_tensor(z_fail[b], dtype=torch.float32)
        mask[:, slot] = True
    td[keys.FAILURE_FEATURES], td[keys.FAILURE_MASK] = features, mask
    if failures:  # the condition of a recovery expert sampled on its own
        td[keys.FAILURE_CONDITION] = features[:, 0]
    normalized = policy.sampler.sample(eps, td, (policy.predict, policy.action_dim), generator=generator)
    return policy.action_normalizer.unnormalize(normalized).clamp(policy.action_low, policy.action_high)


def holes(run, z_fail: np.ndarray, samples: int, split: str) -> None:
    recipe = run.recipe
    env = op.ObjectPacking(batch_size=samples, seed=0, split=split)
    obs = env.reset()[keys.OBSERVATION]
    policy = build_policy(run, seed=1)
    generator = torch.Generator().manual_seed(0)
    max_failures = int(recipe.failures["max_failures"])
    graph = recipe.cfg["graph"]
    terms = graph["terms"] if isinstance(graph, dict) else []
    reduce = next((t.get("reduce", "sum") for t in terms if t.get("foreach")), None)
    graphs = {f"ccdp ({reduce})": graph}
    if reduce is not None:
        other = copy.deepcopy(graph)
        for t in other["terms"]:
            if t.get("foreach"):
                t["reduce"] = "mean" if reduce == "sum" else "sum"
        graphs[f"ccdp ({'mean' if reduce == 'sum' else 'sum'})"] = other
    recovery = next((t["expert"] for t in terms if t.get("foreach")), None)
    print(f"holes  share of {samples} chunks released over basket 0 / 1 / 2 / none ({split} observations)")
    rows = [("no failure", next(iter(graphs.values())), [])]
    for b in range(op.NUM_BASKETS):
        if recovery is not None:
            rows.append((f"recovery alone, z^f_{b}", recovery, [b]))
        for name, g in graphs.items():
            rows.append((f"{name}, failed {{{b}}}", g, [b]))
    for pair in itertools.combinations(range(op.NUM_BASKETS), 2):
        for name, g in graphs.items():
            rows.append((f"{name}, failed {set(pair)}", g, list(pair)))
    for label, g, failed in rows:
        if isinstance(g, str):  # one expert on its own: z^f as its failure condition
            g = {"base": g, "terms": []}
        eps = compose(g, run.experts, num_train_steps=policy.sampler.schedule.num_steps)
        chunks = sample(policy, eps, obs, failed, z_fail, max_failures, generator)
        share = basket_shares(chunks)
        print(f"  {label:32} " + " ".join(f"{s:.3f}" for s in share)
              + (f"   into failed: {share[failed].sum():.3f}" if failed else ""))


def exact(run, demos, samples: int) -> None:
    chunks = demos[keys.ACTION_CHUNK]
    means = run.normalizers.action.normalize(chunks).reshape(len(chunks), -1).double()
    schedule = build_schedule(run.recipe.diffusion)
    weights = torch.full((len(means),), 1.0 / len(means), dtype=torch.float64)
    eps = ComposedMixtureEps([(1.0, weights)], schedule, means, 0.005, report_mix=False)
    sampler = build_sampler(run.recipe.sampler, schedule)
    out = sampler.sample(eps, TensorDict({}, batch_size=[samples]), tuple(chunks.shape[1:]),
                         generator=torch.Generator().manual_seed(0))
    share = basket_shares(run.normalizers.action.unnormalize(out))
    print("exact  demonstrated chunks' exact denoiser, basket 0 / 1 / 2 / none: " + " ".join(f"{v:.3f}" for v in share))


class TemperedDDPM(DDPMSampler):
    """DDPM whose added noise is scaled by ``tau`` (a lower sampling temperature; ``tau`` = 1: DDPM itself)."""

    def __init__(self, schedule, tau: float, clip_x0: float | None = 1.0):
        super().__init__(schedule, clip_x0=clip_x0)
        self.tau = float(tau)

    def coefficients_key(self) -> tuple:
        return (*super().coefficients_key(), self.tau)

    def coefficients(self, t, t_prev):
        c = dict(super().coefficients(t, t_prev))
        c["sigma"] = c["sigma"] * self.tau
        return c


def release(run, samples: int, split: str) -> None:
    """Where the run's graph (no failure) releases its cubes: the (Chebyshev) distance of the chunk's last
    waypoint to the nearest basket centre, under the recipe's sampler, DDPM at temperatures 1 / 0.7 / 0.5 and DDIM (η = 0)."""
    env = op.ObjectPacking(batch_size=samples, seed=0, split=split)
    obs = env.reset()[keys.OBSERVATION]
    policy = build_policy(run, seed=1)
    eps = compose(run.recipe.cfg["graph"], run.experts, num_train_steps=policy.sampler.schedule.num_steps)
    schedule, clip = policy.sampler.schedule, run.recipe.cfg["sampler"].get("clip_x0", 1.0)
    samplers = {f"recipe's ({run.recipe.cfg['sampler']['type']})": policy.sampler}
    samplers.update({f"DDPM, temperature {tau}": TemperedDDPM(schedule, tau, clip) for tau in (1.0, 0.7, 0.5)})
    samplers.update({f"DDIM {k} steps, eta 0": build_sampler({"type": "ddim", "steps": k, "eta": 0.0},
                                                              schedule) for k in (100, 25)})
    mids = (op.BASKETS[:-1] + op.BASKETS[1:]) / 2
    print(f"release  {samples} {split} chunks, no failure: share of release points whose distance to the nearest "
          "basket centre is < 3.5 cm (inside a shaft) / < 7 cm / > 10 cm; nearest basket 0 / 1 / 2; far ones' "
          "median distance to a point halfway between two neighbouring baskets")
    for label, sampler in samplers.items():
        policy.sampler = sampler
        last = sample(policy, eps, obs, [], np.zeros((op.NUM_BASKETS, 2)), 1, torch.Generator().manual_seed(0))
        last = last[:, -1, :2].numpy()
        d = np.abs(last[:, None, :] - op.BASKETS[None]).max(-1)  # [n, 3]: Chebyshev, as over_shaft measures
        near, far = d.min(1), d.min(1) > 0.10
        between = np.linalg.norm(last[far][:, None] - mids[None], axis=-1).min(1) if far.any() else np.array([np.nan])
        print(f"  {label:24} {ci(int((near < 0.035).sum()), samples)}  {ci(int((near < 0.07).sum()), samples)}  "
              f"{ci(int(far.sum()), samples)}  nearest {np.round(np.bincount(d.argmin(1), minlength=3) / samples, 2)}"
              f"  halfway {np.median(between):.3f} m")


def with_reduce(run, reduce: str):
    """The same trained run, its ``foreach`` terms reduced by ``reduce``."""
    terms = run.recipe.cfg["graph"]["terms"]
    overrides = [f"graph.terms.{j}.reduce={reduce}" for j, t in enumerate(terms) if t.get("foreach")]
    return TrainedRun(run.path, load_recipe(run.path / "recipe.yaml", overrides), run.experts, run.normalizers)


def reduces(run, episodes: int, split: str) -> None:
    print(f"reduce  {episodes} {split} episodes, the same experts")
    for reduce in ("sum", "mean"):
        r = evaluate(with_reduce(run, reduce), episodes, split=split, progress=False)
        n = episodes
        lo, hi = r["implicit_objective_ci95"] or (0.0, 0.0)
        print(f"  {reduce:5} success {ci(round(r['success_rate'] * n), n)}  implicit {r['implicit_objective_rate']:.2f} "
              f"[{lo:.2f}, {hi:.2f}]  attempts {r['mean_attempts']:.2f}  repeat {r['repeat_failure_rate']:.2f}")


def rollout(run, episodes: int, split: str) -> None:
    recipe = run.recipe
    env = make_eval_env(recipe, episodes, seed=0, split=split)
    base = env.base_env
    policy = build_policy(run, seed=2)
    td = env.reset()
    verdicts: dict[str, int] = {}
    memory_ok = checks = 0
    failures = np.zeros(episodes, dtype=np.int64)
    done = np.zeros(episodes, dtype=bool)
    for _ in range(int(recipe.eval["max_attempts"])):
        recorded = td[keys.FAILURE_MASK].sum(-1).numpy()
        live = ~done
        memory_ok += int((recorded[live] == np.minimum(failures[live], recipe.failures["max_failures"])).sum())
        checks += int(live.sum())
        td = env.step(policy(td))
        nxt = td["next"]
        for i in np.flatnonzero(live):
            verdicts[base.last[i].verdict] = verdicts.get(base.last[i].verdict, 0) + 1
        failures += (nxt[keys.FAILURE].reshape(-1).numpy() & live)
        done |= nxt["done"].reshape(-1).numpy()
        td = nxt
    total = sum(verdicts.values())
    print(f"rollout  {episodes} {split} episodes of the run's policy: success {ci(int(td[keys.SUCCESS].sum()), episodes)}")
    for v, k in sorted(verdicts.items()):
        print(f"  {v:10} {ci(k, total)} of {total} attempts")
    print(f"  memory holds exactly the episode's failures before each attempt: {ci(memory_ok, checks)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--split", default="val")
    parser.add_argument("--demos", help="the run's demonstrations (default RUN/demos; reproduce keeps them beside)")
    parser.add_argument("--parts", default="replay,geometry,exact,holes,release,reduce,rollout")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = load_run(args.run)
    drawn = run  # the sampled parts draw one chunk per row: the run's candidate chunks left out
    if run.recipe.candidates is not None:
        drawn = TrainedRun(run.path, load_recipe(run.path / "recipe.yaml", ["candidates=null"]), run.experts,
                           run.normalizers)
    parts = args.parts.split(",")
    if "replay" in parts:
        replay(args.split, args.episodes)
    z_fail = full_basket_failures()
    if "geometry" in parts and run.recipe.failures["feature"] == "final_state":
        geometry(run, load_demos(args.demos or run.path / "demos")[0], z_fail)
    if "exact" in parts:
        exact(run, load_demos(args.demos or run.path / "demos")[0], args.samples)
    if "holes" in parts:
        holes(drawn, z_fail, args.samples, args.split)
    if "release" in parts:
        release(drawn, args.samples, args.split)
    if "reduce" in parts:
        reduces(run, args.episodes, args.split)
    if "rollout" in parts:
        rollout(run, args.episodes, args.split)


if __name__ == "__main__":
    main()
