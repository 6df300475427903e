"""Diagnosis: how does the composition degrade as failures accumulate?

For a trained CCDP run on door_opening (DO) or button_pressing (BP), this probes one attempt's
action distribution after N recorded failures, for several samplers, at the observation (and, for
DO, the history) the env gives at the start of that attempt:

- ``recovery``: the recovery expert alone (N = 1), and for N > 1 its own composition without
  prior/state/history, i.e. the recipe's graph minus every non-``foreach`` term:
  ε = ε_prior + Σ_i w_z (ε_recovery(z_i) − ε_prior);
- ``ccdp``: the full composed sampler exactly as the recipe's graph composes it
  (``build_policy(run).eps`` and its sampler; failures given as ``FailureMemory`` records them,
  raw key features in env units, each expert normalizes its own conditions);
- ``oracle-δz``: "a perfect recovery term" — samples of the learned prior + state composition
  (the recipe's non-``foreach`` terms with their after-failure weights, so no history), rejected
  when within δ_z of a recorded failure (squared normalized key-feature distance, the recovery
  data's own definition of the hole): the exact product prior·state·Π_i 1[‖z − z_i‖² > δ_z] of the
  same learned prior/state. The gap ``ccdp`` → ``oracle-δz`` is what the learned recovery terms
  and their guided composition lose; ``oracle-δz`` → ``target`` is what the learned prior + state
  (and the δ_z definition of a hole) lose;
- ``oracle-mode`` (DO): the same proposal, rejected when of a failed mechanism (by the nearest
  demonstration's mode): a perfect *mode* recovery term on the learned prior + state;
- ``product-pred`` (DO, needs N = 1 first in ``--failures``): no sampling, a prediction: the pick rate an
  *exact* sampler of the product prior·state·Π_i r_i would reach if each learned recovery term r_i
  kept the leak into its failed mode that the recovery expert alone shows at N = 1 (h_m such that
  q_m h_m / (q_m h_m + 1 − q_m) is its share in mode m when m failed, q = the prior + state mode
  shares) and were flat elsewhere:
  pick = q(R) / (q(R) + Σ_{m∈F} h_m q_m). ``ccdp`` below it = loss of the sampler (the guided sum
  is not the product); ``product-pred`` below ``target`` = loss of the experts (leaky terms compound);
- ``target``: the exact avoidance target, the demonstrations' distribution minus the failed
  modes (DO: demonstration chunks of the not-failed mechanisms, i.e. their demonstrated shares
  renormalized; BP: samples uniform over the square minus the holes), measured like the others;
- ``dp``: the floor, a sampler that ignores its failures: the run's own graph with an empty
  failure memory (prior + state + history, all weights as before a failure), at the same
  post-failure observation/history (DO: after really executing the last failed chunk in the
  env, so the history shows it, as DP's does).

Numbers (proportions carry a Wilson 95 % interval, ``ccdp.evaluate.metrics.wilson_interval``):

DO (modes = the 4 mechanisms; a chunk's mode = the ``mode`` label of its nearest demonstration
chunk, squared distance in the normalized key-feature space):
- ``pick``: share of sampled chunks whose mode was not yet failed (target 1.0; DP ≈ (4 − N)/4);
- ``opens``: share of sampled chunks that, executed in the env (MuJoCo), open the door for at least
  one not-yet-failed mechanism (the physical version of ``pick``);
- ``attempt success``: the chance that this attempt opens the door when the hidden mechanism is
  uniform over the not-yet-failed ones (mean over them of the share of chunks that open it); the
  target gives 1 / (4 − N) (a perfect searcher's next attempt), a sampler ignoring failures less;
- ``repeat``: share within δ_z of one of the N recorded failures (the eval's repeat metric);
- ``off``: share farther than δ_z from every demonstration chunk (off the demonstrated support);
- ``tv``: total-variation distance between the sampler's shares over the not-failed modes
  (among its picks of them) and the target's (the demonstrated shares renormalized), averaged
  over the failed sets; 0 at N = 3 by construction;
- ``accept`` (oracle only): the share of the prior + state proposals the rejection kept.
The N failed mechanisms run over every set of N distinct mechanisms (rows spread evenly). Failed
chunks come from two sources: ``demo`` (a demonstration chunk of the failed mechanism, as the
first prototype did) and ``policy`` (a chunk the run's own first-attempt policy sampled and that is
classified to the failed mechanism, as failures occur in evaluation).

Every distance is measured in the normalized action space, whatever the run's key feature: the experts get the
failures as the failure memory records them (the chunk, or its code under ``feature: learned``), and the holes
are measured on the chunks (``--hole-delta-z``, required for a learned feature, so that two runs with different
features are measured alike). The ``recovery`` sampler is the graph's ``foreach`` terms alone: with a
set-conditioned recovery expert (one term, no ``foreach``) it is the prior.

BP (z = the pressed point; δ_z = squared distance in [-1, 1]², a hole of radius √δ_z / 2 in the
unit square; failures: N uniformly random presses that missed the scene's hidden button, r = 0.125):
- ``hole``: share of samples within δ_z of one of the N failures (target 0; the ``uniform`` row,
  uniform samples that ignore the failures, gives the holes' area share);
- ``hit``: share of samples that would press the scene's button (within r of it): the per-attempt
  success chance, the number the search's success depends on (a press inside a hole may still hit:
  a hole of radius 0.2 around a press that missed by ≥ 0.125 can cover part of the button; the
  exact δ_z target excludes that part, its ceiling);
- ``rim``: share in the band just outside the holes (δ_z ≤ d² < (√δ_z + 0.1)²): above the target
  = mass pushed out to the hole's edge, below = holes wider than δ_z;
- ``product-pred`` (needs N = 1 first in ``--failures``): the hole share an exact sampler of
  prior·state·Π_i r_i would give if each learned recovery term kept its N = 1 leak h (inside its
  hole, relative to outside; h from the recovery expert's hole share at N = 1 against prior +
  state's), by importance weights h^k on the prior + state pool (k = holes containing the point);
- ``std``: the samples' standard deviation per axis (raw units; uniform over the square: 0.29);
- ``tv``: total-variation distance between the 4 × 4-cell histogram of the samples outside the
  holes and the target's (a large target sample); the ``target`` row's own ``tv`` (a target sample
  of the same size) is the estimator's noise floor.

    python benchmarks/studies/diagnosis.py RUN [--failures 1 2 3] [--samples 400] [--seed 0] [--out runs/diag]

Deterministic for a seed: every table entry draws from its own generator, seeded from
(seed, task, N, failure source, sampler). Writes ``OUT/<task>.md`` and ``OUT/<task>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
import zlib
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.composers import compose
from ccdp.demos.dataset import load_demos
from ccdp.evaluate.metrics import wilson_interval
from ccdp.config.load import load_recipe
from ccdp.policy.assembly import build_policy
from ccdp.runs.loading import load_run
from ccdp.experts.key_encoder import LEARNED
from ccdp.tasks import make_env, task_info
from ccdp.tasks.key_features import chunk_normalizer

DO_FAILURES = [1, 2, 3]
BP_FAILURES = [1, 2, 4, 8, 16, 30]
BP_PRESS_RADIUS = 0.125  # ccdp.tasks.button_pressing.EFFECTIVE_PRESS_RADIUS
RIM_WIDTH = 0.1  # normalized units, the band outside a hole counted by `rim`


# ----------------------------------------------------------------------------- helpers
def generator(seed: int, *labels) -> torch.Generator:
    """A generator of its own for one table entry: seeded from the seed and the entry's labels."""
    words = [int(seed)] + [zlib.crc32(str(label).encode()) for label in labels]
    return torch.Generator().manual_seed(int(np.random.SeedSequence(words).generate_state(1)[0]))


def proportion(k: int, n: int) -> dict:
    return {"k": int(k), "n": int(n), "p": k / n if n else None, "ci": wilson_interval(int(k), int(n))}


def sub_graphs(graph: dict) -> tuple[dict, dict]:
    """(recovery-only, prior+state after a failure) sub-graphs of a recipe's ``{base, terms}`` graph."""
    terms = graph.get("terms", []) if isinstance(graph, dict) else []
    recovery = {"base": graph["base"], "terms": [t for t in terms if t.get("foreach")]}
    state_terms = []
    for t in terms:
        if t.get("foreach"):
            continue
        w = t.get("weight", 1.0)
        if isinstance(w, dict) and "after_failure" in w:
            w = w["after_failure"]
        if w != 0:
            state_terms.append({**t, "weight": w})
    return recovery, {"base": graph["base"], "terms": state_terms}


class Probe:
    """The run's experts, sampler and units; draws raw action chunks [M, L, d_a] from a graph."""

    def __init__(self, run_dir: str, demos_dir: str | None, seed: int, overrides: tuple[str, ...] = (),
                 hole_delta_z: float | None = None):
        self.run = load_run(run_dir)
        if overrides:  # sampler / weights / corrector of the sampling side only: the trained experts stay
            self.run = dataclasses.replace(self.run, recipe=load_recipe(self.run.path / "recipe.yaml", overrides))
        self.recipe = self.run.recipe
        self.policy = build_policy(self.run, seed=seed)
        schedule_steps = self.policy.eps.module.num_train_steps
        recovery_graph, state_graph = sub_graphs(self.recipe.graph)
        self.graphs = {
            "recovery": compose(recovery_graph, self.run.experts, num_train_steps=schedule_steps),
            "ccdp": self.policy.eps,
            "prior_state": compose(state_graph, self.run.experts, num_train_steps=schedule_steps),
        }
        self.shape = tuple(self.recipe.action_shape)
        self.feature = self.recipe.failures["feature"]
        if self.feature not in ("action", LEARNED):
            raise SystemExit(f"{run_dir}: key feature {self.feature!r}; this probe needs 'action' or 'learned'")
        if hole_delta_z is None and self.feature != "action":
            raise SystemExit(f"{run_dir}: key feature {self.feature!r}: give --hole-delta-z, the holes' squared "
                             "radius in the normalized action space")
        # the holes and every distance below are measured in the normalized action space, whatever the run's key
        # feature, so that runs with different features are measured alike; δ_z is their squared radius
        self.delta_z = float(self.recipe.failures["delta_z"] if hole_delta_z is None else hole_delta_z)
        self.max_failures = int(self.recipe.failures["max_failures"])
        self.z_norm = chunk_normalizer(self.run.normalizers.action, self.recipe.horizon.predict)
        self.key_encoder = self.run.normalizers.key_encoder
        self.feature_dim = self.run.normalizers.key_feature.dim
        demos_path = Path(demos_dir) if demos_dir else self.run.path / "demos"
        self.demos, _ = load_demos(demos_path, task=self.recipe.task)
        self.seed = seed

    def draw(self, graph: str, td: TensorDict, g: torch.Generator) -> torch.Tensor:
        """Sample ``td``'s batch from graph ``graph``, un-normalize and clip as the policy does."""
        normalized = self.policy.sampler.sample(self.graphs[graph], td.clone(), self.shape, generator=g)
        chunk = self.policy.action_normalizer.unnormalize(normalized)
        return torch.maximum(torch.minimum(chunk, self.policy.action_high), self.policy.action_low)

    def z(self, chunks: torch.Tensor) -> torch.Tensor:
        """The flat chunk in the normalized action space [..., L * d_a]: the units of every distance measured."""
        return self.z_norm.normalize(chunks.flatten(-2))

    def recorded_feature(self, chunks: torch.Tensor) -> torch.Tensor:
        """The run's raw key feature of chunks [..., L, d_a] as the failure memory records it [..., d_z]."""
        if self.feature == LEARNED:
            return self.key_encoder(chunks.reshape(-1, *chunks.shape[-2:])).reshape(*chunks.shape[:-2], -1)
        return chunks.flatten(-2)

    def failures_td(self, base: TensorDict, failed: torch.Tensor | None) -> TensorDict:
        """``base``'s conditions + the failure memory holding the raw failed chunks [M, N, L, d_a] (N may be 0),
        laid out as ``FailureMemory`` writes it: N_max slots, the first N filled."""
        td = base.clone()
        M = td.batch_size[0]
        td[keys.FAILURE_FEATURES] = torch.zeros(M, self.max_failures, self.feature_dim)
        td[keys.FAILURE_MASK] = torch.zeros(M, self.max_failures, dtype=torch.bool)
        if failed is not None and failed.shape[1] > 0:
            failed = failed[:, -self.max_failures:]  # FailureMemory drops the oldest beyond N_max
            n = failed.shape[1]
            td[keys.FAILURE_FEATURES][:, :n] = self.recorded_feature(failed)
            td[keys.FAILURE_MASK][:, :n] = True
        return td

    def min_d2(self, chunks: torch.Tensor, failed: torch.Tensor) -> torch.Tensor:
        """[M] squared normalized distance of each row's chunk to the nearest of its failures [M, N, L, d_a]."""
        return (self.z(chunks).unsqueeze(1) - self.z(failed)).square().sum(-1).min(1).values

    def far_from_failures(self, pool: torch.Tensor, failed: torch.Tensor) -> torch.Tensor:
        """[M, P] bool: pool chunk p [P, L, d_a] is farther than δ_z from every failure of row m [M, N, L, d_a]."""
        zp = self.z(pool)
        return torch.stack([((zp.unsqueeze(1) - self.z(f).unsqueeze(0)).square().sum(-1) > self.delta_z).all(1)
                            for f in failed])


def reject(pool: torch.Tensor, accepted: torch.Tensor, g: torch.Generator):
    """Exact rejection sampling with ``pool`` [P, ...] as the proposal: per row m, a uniformly chosen pool entry
    among those ``accepted`` [M, P] for it. Returns (samples [M', ...], the rows kept [M'] (a row where nothing
    was accepted is dropped), the mean acceptance)."""
    out, rows = [], []
    for i, ok in enumerate(accepted):
        idx = ok.nonzero().squeeze(1)
        if idx.numel():
            out.append(pool[idx[torch.randint(idx.numel(), (1,), generator=g)]])
            rows.append(i)
    return torch.cat(out), torch.tensor(rows, dtype=torch.long), float(accepted.float().mean())


def print_table(title: str, header: list[str], rows: list[list[str]]) -> str:
    lines = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    return text


def fmt(p: dict | None) -> str:
    if p is None or p["p"] is None:
        return "—"
    lo, hi = p["ci"]
    return f"{p['p']:.3f} [{lo:.2f}, {hi:.2f}]"


# ----------------------------------------------------------------------------- door opening
def do_diagnosis(probe: Probe, failures: list[int], M: int) -> tuple[dict, str]:
    recipe, seed = probe.recipe, probe.seed
    h = recipe.horizon
    modes_n = task_info(recipe.task).num_modes
    demo_chunks, demo_modes = probe.demos[keys.ACTION_CHUNK].float(), probe.demos[keys.MODE].long().reshape(-1)
    demo_z = probe.z(demo_chunks)
    demo_share = torch.bincount(demo_modes, minlength=modes_n).float() / demo_modes.numel()

    def classify(chunks):
        d2 = torch.cdist(probe.z(chunks), demo_z).square()
        d2min, nearest = d2.min(1)
        return demo_modes[nearest], d2min

    # one env of M scenes: the attempt's start (its reset), the post-failure state, and the judge of chunks
    judge = make_env(recipe.task, batch_size=M, seed=seed, split="val", history=h.history, predict=h.predict,
                     execute=h.execute, max_attempts=10 ** 9, **recipe.task_args)
    judge_td = judge.reset()
    base = TensorDict({k: judge_td[k] for k in (keys.OBSERVATION, keys.HISTORY) if k in judge_td.keys()},
                      batch_size=[M])

    def opens(chunks):
        """[M', modes] bool: whether each chunk, executed in the env (physics), opens the door of each mechanism."""
        out = torch.zeros(chunks.shape[0], modes_n, dtype=torch.bool)
        for lo in range(0, chunks.shape[0], M):
            part = chunks[lo:lo + M]
            padded = torch.zeros(M, *part.shape[1:])
            padded[: part.shape[0]] = part
            for m in range(modes_n):
                for i in range(M):
                    judge.scenarios[i] = {"mechanism": m}
                    judge.apply_scenario(i, judge.scenarios[i])
                td = judge_td.clone()
                td[keys.ACTION] = padded[:, : h.execute]
                out[lo:lo + part.shape[0], m] = judge.step(td)["next", keys.SUCCESS].reshape(-1)[: part.shape[0]]
        return out

    # the first attempt's own samples: the pool of policy-sampled failures, and the N = 0 shares
    pool = probe.draw("ccdp", probe.failures_td(base, None), generator(seed, "do", 0, "pool"))
    pool_modes, pool_d2 = classify(pool)
    first_share = torch.bincount(pool_modes, minlength=modes_n).float() / M
    ps0 = probe.draw("prior_state", probe.failures_td(base, None), generator(seed, "do", 0, "prior_state"))
    ps0_modes, _ = classify(ps0)
    ps_share = torch.bincount(ps0_modes, minlength=modes_n).float() / M
    # the oracle's proposal: prior + state at the attempt's start (no history after a failure)
    proposal = torch.cat([probe.draw("prior_state", probe.failures_td(base, None),
                                     generator(seed, "do", "proposal", k)) for k in range(4)])
    proposal_modes, _ = classify(proposal)

    def metrics(chunks, failed, failed_sets, extra=None):
        sampled, d2demo = classify(chunks)
        M_ = chunks.shape[0]
        not_failed = torch.tensor([int(sampled[i]) not in failed_sets[i] for i in range(M_)])
        repeat = probe.min_d2(chunks, failed) < probe.delta_z
        off = d2demo > probe.delta_z
        opened = opens(chunks)  # [M_, modes]
        remaining = torch.tensor([[m not in failed_sets[i] for m in range(modes_n)] for i in range(M_)])
        opens_left = (opened & remaining).any(1)
        success = ((opened & remaining).sum(1).float() / remaining.sum(1)).mean()  # hidden mechanism ~ U(remaining)
        tvs, weights = [], []
        for fs in sorted(set(failed_sets)):
            rows = torch.tensor([s == fs for s in failed_sets])
            keep = rows & not_failed
            remaining = [m for m in range(modes_n) if m not in fs]
            target = demo_share[remaining] / demo_share[remaining].sum()
            if keep.sum() == 0:
                continue
            got = torch.stack([(sampled[keep] == m).float().mean() for m in remaining])
            tvs.append(0.5 * float((got - target).abs().sum()))
            weights.append(int(rows.sum()))
        out = {"pick": proportion(int(not_failed.sum()), M_), "opens": proportion(int(opens_left.sum()), M_),
               "success": float(success), "repeat": proportion(int(repeat.sum()), M_),
               "off": proportion(int(off.sum()), M_),
               "tv": float(np.average(tvs, weights=weights)) if tvs else None}
        return {**out, **(extra or {})}

    results = {"task": recipe.task, "run": str(probe.run.path), "samples": M, "seed": seed,
               "delta_z": probe.delta_z, "formula": probe.policy.eps.formula(),
               "demo_share": demo_share.tolist(), "first_attempt_share": first_share.tolist(),
               "prior_state_share": ps_share.tolist(),
               "first_attempt_off": float((pool_d2 > probe.delta_z).float().mean()),
               "first_attempt_success": float(opens(pool).float().mean()), "rows": []}
    md = [f"## {recipe.task}: {probe.run.path}\n", f"`{probe.policy.eps.formula()}`; δ_z = {probe.delta_z}; "
          f"{M} samples per entry; seed {seed}.\n",
          f"Mode shares (lift, pull, slide_left, slide_right): demonstrations "
          f"{', '.join(f'{x:.2f}' for x in demo_share)}; CCDP's first attempt (N = 0) "
          f"{', '.join(f'{x:.2f}' for x in first_share)}; learned prior + state "
          f"{', '.join(f'{x:.2f}' for x in ps_share)}. CCDP's first attempt: off-support "
          f"{results['first_attempt_off']:.3f}, attempt success (physics, mechanism uniform) "
          f"{results['first_attempt_success']:.3f}.\n"]

    for source in ("demo", "policy"):
        table, leak = [], None
        for n in failures:
            if n >= modes_n:
                continue
            g = generator(seed, "do", n, source, "failures")
            sets = list(itertools.combinations(range(modes_n), n))
            failed_sets = [sets[i % len(sets)] for i in range(M)]
            failed = torch.empty(M, n, *probe.shape)
            for i, fs in enumerate(failed_sets):
                for j, m in enumerate(fs):
                    bank = demo_chunks[demo_modes == m] if source == "demo" else pool[pool_modes == m]
                    if bank.shape[0] == 0:
                        raise SystemExit(f"no {source} chunk of mechanism {m} to use as a failure")
                    failed[i, j] = bank[torch.randint(bank.shape[0], (1,), generator=g)]
            # the attempt's start as the env gives it: the last failed chunk really executed in a scene
            # whose (hidden) mechanism is one not yet failed, so the history shows that failed chunk
            td = judge.reset()
            for i, fs in enumerate(failed_sets):
                truth = next(m for m in range(modes_n) if m not in fs)
                judge.scenarios[i] = {"mechanism": truth}
                judge.apply_scenario(i, judge.scenarios[i])
            td[keys.ACTION] = failed[:, -1, : h.execute]
            nxt = judge.step(td)["next"]
            if not bool(nxt[keys.FAILURE].all()):
                print(f"warning: N={n} {source}: {int((~nxt[keys.FAILURE]).sum())} failed chunks opened the door")
            after = TensorDict({k: nxt[k] for k in (keys.OBSERVATION, keys.HISTORY) if k in nxt.keys()},
                               batch_size=[M])
            with_failures = probe.failures_td(after, failed)
            row = {"N": n, "source": source}
            for name, graph, td_in in (("recovery", "recovery", with_failures), ("ccdp", "ccdp", with_failures),
                                       ("dp", "ccdp", probe.failures_td(after, None))):
                chunks = probe.draw(graph, td_in, generator(seed, "do", n, source, name))
                row[name] = metrics(chunks, failed, failed_sets)
                if name == "recovery" and n == 1:  # each recovery term's own leak into its failed mode
                    sampled, _ = classify(chunks)
                    share = torch.tensor([float((sampled[[fs == (m,) for fs in failed_sets]] == m).float().mean())
                                          for m in range(modes_n)])
                    # invert share = q h / (q h + 1 − q) for h (the leak that reproduces this N = 1 share)
                    leak = share * (1 - ps_share) / (ps_share * (1 - share)).clamp(min=1e-9)
            if leak is not None:
                # an exact sampler of the product of the N learned recovery terms on prior + state, if each
                # term keeps its N = 1 leak h_m (share in its failed mode relative to prior + state's) and
                # is flat elsewhere: pick = q(R) / (q(R) + Σ_{m∈F} h_m q_m), q = prior + state mode shares
                preds = []
                for fs in failed_sets:
                    kept = sum(float(ps_share[m]) for m in range(modes_n) if m not in fs)
                    preds.append(kept / (kept + sum(float(leak[m] * ps_share[m]) for m in fs)))
                row["product-pred"] = {"pick": float(np.mean(preds)), "leak": leak.tolist()}
            # perfect recovery terms on the learned prior + state: reject what is within δ_z of a failure
            # (the recovery data's definition), or what is of a failed mechanism (nearest demonstration's mode)
            for name, accepted in (
                    ("oracle-δz", probe.far_from_failures(proposal, failed)),
                    ("oracle-mode", torch.stack([~torch.isin(proposal_modes, torch.tensor(fs))
                                                 for fs in failed_sets]))):
                chunks, ok, acc = reject(proposal, accepted, generator(seed, "do", n, source, name))
                row[name] = metrics(chunks, failed[ok], [failed_sets[i] for i in ok.tolist()], {"accept": acc})
            # the exact target: a demonstration chunk of a not-failed mechanism (uniform over those demos,
            # i.e. the remaining mechanisms' demonstrated shares renormalized)
            gt = generator(seed, "do", n, source, "target")
            target = torch.empty_like(failed[:, 0])
            for i, fs in enumerate(failed_sets):
                bank = demo_chunks[~torch.isin(demo_modes, torch.tensor(fs))]
                target[i] = bank[torch.randint(bank.shape[0], (1,), generator=gt)]
            row["target"] = metrics(target, failed, failed_sets)
            results["rows"].append(row)
            for name in ("dp", "recovery", "ccdp", "product-pred", "oracle-δz", "oracle-mode", "target"):
                if name == "product-pred":
                    if name in row:
                        table.append([str(n), name, f"{row[name]['pick']:.3f}"] + [""] * 7)
                    continue
                r = row[name]
                table.append([str(n), name, fmt(r["pick"]), fmt(r["opens"]), f"{r['success']:.3f}",
                              fmt(r["repeat"]), fmt(r["off"]),
                              "—" if r["tv"] is None else f"{r['tv']:.3f}",
                              f"{r['accept']:.3f}" if "accept" in r else "", str(r["pick"]["n"])])
        md.append(print_table(f"{recipe.task}, failed chunks from: {source}",
                              ["N", "sampler", "pick (not-failed mode)", "opens a not-failed mechanism",
                               "attempt success", "repeat (within δ_z)", "off-support",
                               "TV to target shares", "accept", "n"], table))
    return results, "\n".join(md)


# ----------------------------------------------------------------------------- button pressing
def bp_diagnosis(probe: Probe, failures: list[int], M: int) -> tuple[dict, str]:
    recipe, seed = probe.recipe, probe.seed
    low, high = (torch.as_tensor(b, dtype=torch.float32) for b in task_info(recipe.task).action_bounds)
    env = make_env(recipe.task, batch_size=M, seed=seed, split="val", history=recipe.horizon.history,
                   predict=recipe.horizon.predict, execute=recipe.horizon.execute, **recipe.task_args)
    start = env.reset()
    base = TensorDict({keys.OBSERVATION: start[keys.OBSERVATION]}, batch_size=[M])
    buttons = torch.as_tensor(np.stack([env.scenarios[i]["button"] for i in range(M)]), dtype=torch.float32)
    rim = (probe.delta_z ** 0.5 + RIM_WIDTH) ** 2

    def uniform(shape, g):
        return low + (high - low) * torch.rand(*shape, low.numel(), generator=g)

    def target_draw(failed, per_row, g):
        """Exact target: uniform over the square minus each row's holes (rejection), ``per_row`` points per row."""
        out = []
        for i in range(failed.shape[0]):
            got = []
            while sum(x.shape[0] for x in got) < per_row:
                cand = uniform((4096,), g).unsqueeze(1)  # [K, 1, 2] (a chunk of one waypoint)
                d2 = probe.min_d2(cand, failed[i].unsqueeze(0).expand(cand.shape[0], *failed.shape[1:]))
                got.append(cand[d2 >= probe.delta_z])
            out.append(torch.cat(got)[:per_row])
        return torch.stack(out, 1).reshape(-1, 1, low.numel())  # [per_row * M, 1, 2], rows in order per draw

    def histogram(points):
        cells = ((points - low) / (high - low) * 4).long().clamp(0, 3)
        return torch.bincount(cells[:, 0] * 4 + cells[:, 1], minlength=16).float()

    def metrics(chunks, failed, btn, reference, extra=None):
        pts = chunks[:, 0]
        d2 = probe.min_d2(chunks, failed)
        inside, ring = d2 < probe.delta_z, (d2 >= probe.delta_z) & (d2 < rim)
        hit = (pts - btn).norm(dim=-1) < BP_PRESS_RADIUS
        hist = histogram(pts[~inside])
        tv = 0.5 * float((hist / hist.sum().clamp(min=1) - reference).abs().sum()) if (~inside).any() else None
        out = {"hole": proportion(int(inside.sum()), len(pts)), "hit": proportion(int(hit.sum()), len(pts)),
               "rim": proportion(int(ring.sum()), len(pts)), "std": pts.std(0).tolist(), "tv": tv}
        return {**out, **(extra or {})}

    proposal = torch.cat([probe.draw("prior_state", probe.failures_td(base, None),
                                     generator(seed, "bp", "proposal", k)) for k in range(20)])
    results = {"task": recipe.task, "run": str(probe.run.path), "samples": M, "seed": seed,
               "delta_z": probe.delta_z, "formula": probe.policy.eps.formula(), "rows": []}
    table, leak = [], None
    for n in failures:
        g = generator(seed, "bp", n, "failures")
        failed = torch.empty(M, n, 1, low.numel())
        for i in range(M):  # presses that missed the scene's button, uniform in the square
            got = 0
            while got < n:
                p = uniform((1,), g)[0]
                if (p - buttons[i]).norm() >= BP_PRESS_RADIUS:
                    failed[i, got, 0] = p
                    got += 1
        big = target_draw(failed, 8, generator(seed, "bp", n, "target-reference"))
        ref_hist = histogram(big[:, 0])
        reference = ref_hist / ref_hist.sum()
        row = {"N": n}
        uni = uniform((M,), generator(seed, "bp", n, "uniform")).unsqueeze(1)
        row["uniform"] = metrics(uni, failed, buttons, reference)
        with_failures = probe.failures_td(base, failed)
        for name, graph, td_in in (("recovery", "recovery", with_failures), ("ccdp", "ccdp", with_failures),
                                   ("dp", "ccdp", probe.failures_td(base, None))):
            chunks = probe.draw(graph, td_in, generator(seed, "bp", n, name))
            row[name] = metrics(chunks, failed, buttons, reference)
        oracle, ok, acc = reject(proposal, probe.far_from_failures(proposal, failed), generator(seed, "bp", n, "oracle"))
        row["oracle-δz"] = metrics(oracle, failed[ok], buttons[ok], reference, {"accept": acc})
        if n == 1:  # each recovery term's own leak h into its hole, relative to prior + state's share 1 − accept
            s, q = row["recovery"]["hole"]["p"], 1 - acc
            leak = s * (1 - q) / (q * (1 - s))
        if leak is not None:
            # an exact sampler of prior·state·Π_i r_i with leaky terms r_i = h inside hole i (relative to
            # outside): importance weights h^(holes containing the proposal point) on the prior + state pool
            zp, shares = probe.z(proposal), []
            for i in range(M):
                k = ((zp.unsqueeze(1) - probe.z(failed[i]).unsqueeze(0)).square().sum(-1) < probe.delta_z).sum(1)
                w = torch.as_tensor(leak, dtype=torch.float64) ** k
                shares.append(float((w * (k > 0)).sum() / w.sum()))
            row["product-pred"] = {"hole": float(np.mean(shares)), "leak": leak}
        target = target_draw(failed, 1, generator(seed, "bp", n, "target"))
        row["target"] = metrics(target, failed, buttons, reference)
        results["rows"].append(row)
        for name in ("uniform", "dp", "recovery", "ccdp", "product-pred", "oracle-δz", "target"):
            if name == "product-pred":
                if name in row:
                    table.append([str(n), name, f"{row[name]['hole']:.3f}"] + [""] * 6)
                continue
            r = row[name]
            table.append([str(n), name, fmt(r["hole"]), fmt(r["hit"]), fmt(r["rim"]),
                          " ".join(f"{s:.2f}" for s in r["std"]), "—" if r["tv"] is None else f"{r['tv']:.3f}",
                          f"{r['accept']:.3f}" if "accept" in r else "", str(r["hole"]["n"])])
    md = [f"## {recipe.task}: {probe.run.path}\n",
          f"`{probe.policy.eps.formula()}`; δ_z = {probe.delta_z} (hole radius {probe.delta_z ** 0.5 / 2:.2f} "
          f"in the unit square); {M} samples per entry; seed {seed}. `target` is the exact avoidance target "
          f"(uniform minus the holes; its `tv` is the estimator's noise floor); `uniform` ignores failures.\n",
          print_table(f"{recipe.task}: N uniformly random missed presses",
                      ["N", "sampler", "in holes", "hit button", "rim", "std (x y)", "TV 4×4", "accept", "n"],
                      table)]
    return results, "\n".join(md)


# ----------------------------------------------------------------------------- main
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a trained CCDP run folder (ccdp run / train)")
    parser.add_argument("--failures", type=int, nargs="+", default=None,
                        help=f"N values (default DO {DO_FAILURES}, BP {BP_FAILURES})")
    parser.add_argument("--samples", type=int, default=400, help="sampled chunks per entry")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/diag")
    parser.add_argument("--demos", default=None, help="the run's demonstrations (default RUN/demos)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--hole-delta-z", type=float, default=None, metavar="D",
                        help="the holes' squared radius in the normalized action space, where every distance is "
                             "measured (default: failures.delta_z of a run whose key feature is the action; "
                             "required for feature: learned, so that both are measured alike)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="recipe overrides of the sampling side (e.g. sampler.corrector.type=smc "
                             "sampler.corrector.particles=8, graph.terms.2.weight=2.0)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    t0 = time.time()
    probe = Probe(args.run, args.demos, args.seed, tuple(args.set), args.hole_delta_z)
    task = probe.recipe.task
    if task == "door_opening":
        results, md = do_diagnosis(probe, args.failures or DO_FAILURES, args.samples)
    elif task == "button_pressing":
        results, md = bp_diagnosis(probe, args.failures or BP_FAILURES, args.samples)
    else:
        parser.error(f"{args.run}: task {task!r}; this diagnosis knows door_opening and button_pressing")
    results["seconds"] = time.time() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{task}.md").write_text(md)
    (out / f"{task}.json").write_text(json.dumps(results, indent=1))
    print(f"{time.time() - t0:.0f} s -> {out / f'{task}.md'}, {out / f'{task}.json'}")


if __name__ == "__main__":
    main()
