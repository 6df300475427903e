"""Per-chunk sampling overhead of ccdp's DP against TorchRL's DiffusionActor.

One action chunk, 100 DDPM steps, at batch 1 (one robot, real-time control), 16 and 100.
Contenders, timed in this one run, interleaved (each repeat times every contender once, in
turn), best of ``--repeats``, with ``torch.set_num_threads(--threads)``:

* ``ccdp``: the reach2d DP (``recipes/reach2d/dp.yaml``): an MLP expert, hidden [128]×3, on
  ``observation``, composed as ``compose("policy", ...)``, sampled by
  ``DDPMSampler(NoiseSchedule.cosine(100)).sample(eps, td, (1, 2), generator)`` (x̂0 clamp,
  finite guards, flags: everything the policy runs).
* ``ccdp expert``: the same sampler on the bare expert TensorDictModule (no composer).
* ``peer``: ``torchrl.modules.DiffusionActor(action_dim=2, score_network=..., num_steps=100)``
  with a plain MLP of the same hidden widths, [128]×3 with Mish, on cat(x, obs, t). The peer's
  default network (2×256, SiLU) is not used: the comparison is at the same network size.
* ``peer, ccdp net``: the same DiffusionActor whose score network is ccdp's very MLPDenoiser
  (with its 64→256→64 time embedding), so that the two differ only in the sampler and the
  TensorDict plumbing. ccdp's denoiser is larger than a bare [128]×3 MLP (the time embedding
  adds two Linear layers and a Mish per step), so this is the like-for-like peer.
* ``floor``: the bare MLPDenoiser forward, 100 times (the network alone, no sampler).

Prints ms per chunk and the ratios ccdp / peer (the target: ≤ 1.5 at batch 1 with the
same steps and network size).

``--ccdp-steps 4 8 16`` (the default) also times ``CCDP dpm:K``: the reach2d CCDP graph, prior + state − prior +
Σ_failures (recovery − prior), three [128]×3 MLP experts with ``--failures`` (4) recorded failures, sampled
with K DPM-Solver++(2M) steps, and prints its ratio to the peer's 100-step chunk (the goal: ≤ 0.2 at batch 1);
``CCDP shared dpm:K`` is the same graph over three views of one network (``recipes/reach2d/ccdp_shared.yaml``'s
layout), evaluated fused.

``--baseline FILE`` also times ``ccdp (baseline)``: the same DP sampled by the ``DDPMSampler`` of
another ``samplers.py`` (e.g. ``git show HEAD~1:ccdp/diffusion/samplers.py > /tmp/old.py``), in the
same interleaved run, for before/after numbers. ``--breakdown`` adds, per batch, where one chunk's
time goes: the sampler alone (an ε module that only writes a constant), and 100 calls each of the
composed ε module, the expert TensorDictModule, ``Expert.predict`` and the bare network.

The prototypes of the last session (P1 a lone-expert graph called straight from the TensorDict,
P2 conditions normalized once per chunk, P3 the time embedding from a table) now live in the
package: ``ComposedEps``'s lone-expert path, ``ExpertCore.net_condition``'s memo and
``TimeEmbedding``'s per-(batch, k) lookup (:mod:`ccdp.experts.memo`), all bit-exact.

``--clock cpu`` times this thread's CPU time instead of the wall clock: on a machine shared with
other processes the wall clock counts the time they hold the core.

    python benchmarks/step_overhead.py [--batches 1 16 100] [--repeats 15] [--threads 1] [--steps 100] [--clock wall|cpu]
                                       [--baseline FILE] [--breakdown]
"""

from __future__ import annotations

import argparse
import time
import warnings

import torch
from tensordict import TensorDict
from torch import nn

warnings.filterwarnings("ignore")

from ccdp import keys  # noqa: E402
from ccdp.composers import compose  # noqa: E402
from ccdp.diffusion import DDPMSampler, DPMSolverSampler, NoiseSchedule  # noqa: E402
from ccdp.experts import ExpertView, build_expert  # noqa: E402

ACTION_SHAPE = (1, 2)
OBS_DIM = 2
HIDDEN = [128, 128, 128]


def ccdp_ccdp(failures: int, batch: int, shared: bool = False):
    """The reach2d CCDP graph (prior + state − prior + Σ_failures (recovery − prior)) with three [128]×3 MLP
    experts as in recipes/reach2d/ccdp_paper.yaml, or (``shared``) three views of ONE nullable network as in
    recipes/reach2d/ccdp_shared.yaml, evaluated fused (one stacked call per step); and a TensorDict holding
    ``failures`` recorded failed chunks per row."""
    shapes = {"observation": (OBS_DIM,), "failure": (ACTION_SHAPE[0] * ACTION_SHAPE[1],)}
    views = [("prior", []), ("state", ["observation"]), ("recovery", ["failure"])]
    if shared:
        net = build_expert({"type": "mlp", "conditions": ["observation", "failure"], "hidden": HIDDEN,
                            "condition_dropout": 0.2}, action_shape=ACTION_SHAPE, condition_shapes=shapes, name="net")
        experts = {name: ExpertView(net, conditions, name=name) for name, conditions in views}
    else:
        experts = {name: build_expert({"type": "mlp", "conditions": conditions, "hidden": HIDDEN},
                                      action_shape=ACTION_SHAPE, condition_shapes=shapes, name=name)
                   for name, conditions in views}
    graph = {"base": "prior", "terms": [{"expert": "state", "weight": 1.0},
                                        {"expert": "recovery", "foreach": "failures", "weight": 1.0}]}
    obs = torch.rand(batch, OBS_DIM) * 2 - 1
    td = TensorDict({keys.OBSERVATION: obs,
                     keys.FAILURES: {"features": torch.randn(batch, failures, shapes["failure"][0]),
                                     "mask": torch.ones(batch, failures, dtype=torch.bool)}}, batch_size=[batch])
    return compose(graph, experts), td


def ccdp_dp():
    expert = build_expert({"type": "mlp", "conditions": ["observation"], "hidden": HIDDEN},
                          action_shape=ACTION_SHAPE, condition_shapes={"observation": (OBS_DIM,)})
    return expert, compose("policy", {"policy": expert})


class CcdpNetAsScore(nn.Module):
    """ccdp's MLPDenoiser behind DiffusionActor's ``score_network(cat(x, obs, t))`` interface."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, model_input: torch.Tensor) -> torch.Tensor:
        x, obs, t = model_input.split([2, OBS_DIM, 1], dim=-1)
        return self.net(x.unsqueeze(1), t.squeeze(-1).long(), obs).squeeze(1)


def plain_mlp(widths) -> nn.Sequential:
    layers = []
    for a, b in zip(widths[:-2], widths[1:-1]):
        layers += [nn.Linear(a, b), nn.Mish()]
    return nn.Sequential(*layers, nn.Linear(widths[-2], widths[-1]))


def load_baseline(path: str):
    """The module of another samplers.py (it imports the installed ccdp.diffusion.schedule)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("baseline_samplers", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def contenders(batch: int, steps: int, baseline=None, ccdp_steps=(), failures: int = 4) -> dict:
    from torchrl.modules import DiffusionActor

    torch.manual_seed(0)
    expert, eps = ccdp_dp()
    sampler = DDPMSampler(NoiseSchedule.cosine(steps))
    obs = torch.rand(batch, OBS_DIM) * 2 - 1
    td = TensorDict({keys.OBSERVATION: obs}, batch_size=[batch])
    generator = torch.Generator().manual_seed(0)
    peer = DiffusionActor(action_dim=2, score_network=plain_mlp([2 + OBS_DIM + 1, *HIDDEN, 2]), num_steps=steps)
    peer_same = DiffusionActor(action_dim=2, score_network=CcdpNetAsScore(expert.net), num_steps=steps)
    peer_td = TensorDict({"observation": obs}, batch_size=[batch])
    net = expert.net
    x = torch.randn(batch, *ACTION_SHAPE)
    obs_in = expert.core.normalizers["observation"].normalize(obs)
    t_steps = [torch.full((batch,), t, dtype=torch.long) for t in range(steps - 1, -1, -1)]

    def floor():
        for t in t_steps:
            net(x, t, obs_in)

    runs = {
        "ccdp": lambda: sampler.sample(eps, td, ACTION_SHAPE, generator),
        "ccdp expert": lambda: sampler.sample(expert, td, ACTION_SHAPE, generator),
        "peer": lambda: peer(peer_td.clone(False)),
        "peer, ccdp net": lambda: peer_same(peer_td.clone(False)),
        "floor": floor,
    }
    for k in ccdp_steps:  # CCDP with few DPM-Solver++(2M) steps, on the same schedule
        solver = DPMSolverSampler(NoiseSchedule.cosine(steps), steps=k, order=min(2, k))
        for build, shared in (("", False), (" shared", True)):
            composed, ccdp_td = ccdp_ccdp(failures, batch, shared)
            runs[f"CCDP{build} dpm:{k}"] = lambda s=solver, e=composed, d=ccdp_td: s.sample(e, d, ACTION_SHAPE,
                                                                                           generator)
    if baseline is not None:
        old = baseline.DDPMSampler(NoiseSchedule.cosine(steps))
        runs["ccdp (baseline)"] = lambda: old.sample(eps, td, ACTION_SHAPE, generator)
    return runs


def breakdown(batch: int, steps: int) -> dict:
    """Parts of one chunk: the sampler with a constant ε, and `steps` calls of each layer of the ε module."""
    torch.manual_seed(0)
    expert, eps = ccdp_dp()
    sampler = DDPMSampler(NoiseSchedule.cosine(steps))
    obs = torch.rand(batch, OBS_DIM) * 2 - 1
    td = TensorDict({keys.OBSERVATION: obs}, batch_size=[batch])
    generator = torch.Generator().manual_seed(0)
    x = torch.randn(batch, *ACTION_SHAPE)
    zero = torch.zeros(batch, *ACTION_SHAPE)
    t_steps = [torch.full((batch,), t, dtype=torch.long) for t in range(steps - 1, -1, -1)]
    obs_in = expert.core.normalizers["observation"].normalize(obs)
    td.set(keys.NOISY_ACTION, x)

    def constant(td):
        return td.set(keys.EPS, zero)

    def calls(fn):
        def run():
            for t in t_steps:
                fn(t)
        return run

    def module_calls(module):
        def call(t):
            td.set(keys.TIMESTEP, t)
            module(td)
        return calls(call)

    return {
        "sampler alone": lambda: sampler.sample(constant, td, ACTION_SHAPE, generator),
        "composed eps": module_calls(eps),
        "expert TDModule": module_calls(expert),
        "Expert.predict": calls(lambda t: expert.predict(x, t, {"observation": obs})),
        "net": calls(lambda t: expert.net(x, t, obs_in)),
    }


CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
clock = time.perf_counter  # set by --clock


def best_of(runs: dict, repeats: int) -> dict:
    """Best wall time (s) of each callable; every repeat runs each once, in turn (interleaved)."""
    with torch.no_grad():
        for fn in runs.values():  # warm-up
            fn()
            fn()
        best = {name: float("inf") for name in runs}
        for _ in range(repeats):
            for name, fn in runs.items():
                start = clock()
                fn()
                best[name] = min(best[name], clock() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 100])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--clock", choices=list(CLOCKS), default="wall",
                        help="wall (perf_counter) or cpu (this thread's CPU time: not counting the time other "
                             "processes hold the core, for a loaded machine)")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--baseline", help="another samplers.py to time as 'ccdp (baseline)'")
    parser.add_argument("--breakdown", action="store_true", help="also time the parts of a ccdp chunk")
    parser.add_argument("--ccdp-steps", type=int, nargs="*", default=[4, 8, 16],
                        help="also time a CCDP chunk (prior, state, recovery over --failures) with this many "
                             "DPM-Solver++(2M) steps, against the peer's 100 (goal: <= 0.2x)")
    parser.add_argument("--failures", type=int, default=4, help="recorded failures in the CCDP chunks")
    args = parser.parse_args()
    global clock
    clock = CLOCKS[args.clock]
    baseline = load_baseline(args.baseline) if args.baseline else None
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), {args.steps} DDPM steps, best of {args.repeats}, "
          f"ms per chunk ({args.clock} clock)")
    names = None
    for batch in args.batches:
        runs = contenders(batch, args.steps, baseline, args.ccdp_steps, args.failures)
        parts = breakdown(batch, args.steps) if args.breakdown else {}
        best = best_of({**runs, **{f"part: {n}": fn for n, fn in parts.items()}}, args.repeats)
        ms = {n: 1e3 * s for n, s in best.items()}
        if names is None:
            names = list(runs)
            print(f"{'batch':>5} " + " ".join(f"{n:>15}" for n in names)
                  + f" {'ccdp/peer':>10} {'ccdp/peer(ccdp net)':>20} {'ccdp/floor':>10}"
                  + (f" {'baseline/peer':>14}" if baseline else ""))
        print(f"{batch:>5} " + " ".join(f"{ms[n]:>15.2f}" for n in names)
              + f" {ms['ccdp'] / ms['peer']:>10.2f} {ms['ccdp'] / ms['peer, ccdp net']:>20.2f}"
              f" {ms['ccdp'] / ms['floor']:>10.2f}"
              + (f" {ms['ccdp (baseline)'] / ms['peer']:>14.2f}" if baseline else ""))
        if args.ccdp_steps:
            for build in ("", " shared"):
                print(f"      CCDP{build}, N = {args.failures} failures, / peer: " + ", ".join(
                    f"dpm:{k} {ms[f'CCDP{build} dpm:{k}'] / ms['peer']:.2f}x" for k in args.ccdp_steps)
                    + "  (goal <= 0.20x)")
        if parts:
            print("      parts (ms per chunk, each layer including the ones below it): "
                  + ", ".join(f"{n} {ms['part: ' + n]:.2f}" for n in parts))


if __name__ == "__main__":
    main()
