"""Per-chunk sampling overhead of ccdp's DP against TorchRL's DiffusionActor (issue 12, item 1).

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
  default network (2×256, SiLU) is not used: the issue asks for the same network size.
* ``peer, ccdp net``: the same DiffusionActor whose score network is ccdp's very MLPDenoiser
  (with its 64→256→64 time embedding), so that the two differ only in the sampler and the
  TensorDict plumbing. ccdp's denoiser is larger than a bare [128]×3 MLP (the time embedding
  adds two Linear layers and a Mish per step), so this is the like-for-like peer.
* ``floor``: the bare MLPDenoiser forward, 100 times (the network alone, no sampler).

Prints ms per chunk and the ratios ccdp / peer (the issue's target: ≤ 1.5 at batch 1 with the
same steps and network size).

``--baseline FILE`` also times ``ccdp (baseline)``: the same DP sampled by the ``DDPMSampler`` of
another ``samplers.py`` (e.g. ``git show HEAD~1:ccdp/diffusion/samplers.py > /tmp/old.py``), in the
same interleaved run, for before/after numbers. ``--breakdown`` adds, per batch, where one chunk's
time goes: the sampler alone (an ε module that only writes a constant), and 100 calls each of the
composed ε module, the expert TensorDictModule, ``Expert.predict`` and the bare network.

``--prototypes`` adds three ε modules, built here outside the package, that measure what the
composer and expert plumbing would save (issue 12; to delete once compose/experts adopt them):
``P1`` a single-expert graph calls ``ExpertCore.predict`` straight from the TensorDict (no
``_GraphEps`` / ``_Scope`` walk, no second TensorDictModule); ``P2`` also normalizes the conditions
once per chunk (they are the same tensor at every step) and calls the net directly; ``P3`` also
evaluates the MLP's first layer from tables under no_grad: the time embedding's contribution per
timestep ([T, H], once) and the conditions' contribution per chunk, so a step is
``linear(a^k) + T[t] + C`` and the remaining layers. Each checks its sample against ``ccdp``'s.

    python benchmarks/step_overhead.py [--batches 1 16 100] [--repeats 15] [--threads 1] [--steps 100]
                                       [--baseline FILE] [--breakdown] [--prototypes]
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
from ccdp.diffusion import DDPMSampler, NoiseSchedule  # noqa: E402
from ccdp.experts import build_expert  # noqa: E402

ACTION_SHAPE = (1, 2)
OBS_DIM = 2
HIDDEN = [128, 128, 128]
PEERS = ("peer", "peer, ccdp net")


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


def contenders(batch: int, steps: int, baseline=None) -> dict:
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
    if baseline is not None:
        old = baseline.DDPMSampler(NoiseSchedule.cosine(steps))
        runs["ccdp (baseline)"] = lambda: old.sample(eps, td, ACTION_SHAPE, generator)
    return runs


class P1SingleExpert:
    """Prototype: a lone-expert graph as ``td -> td.set(eps, core.predict(...))``."""

    def __init__(self, expert):
        self.core, self.keys = expert.core, dict(expert.condition_keys)

    def __call__(self, td):
        conditions = {c: td.get(k, None) for c, k in self.keys.items()}
        return td.set(keys.EPS, self.core.predict(td.get(keys.NOISY_ACTION), td.get(keys.TIMESTEP), conditions))


class P2ConditionCache(P1SingleExpert):
    """Prototype: P1, conditions normalized once per chunk (keyed on the tensor and the versions), net called directly."""

    def __init__(self, expert):
        super().__init__(expert)
        self.cache = {}

    def condition(self, name, value):
        normalizer = self.core.normalizers[name]
        key = (value._version, normalizer.low._version, normalizer.high._version)
        hit = self.cache.get(name)
        if hit is not None and hit[0] is value and hit[1] == key:
            return hit[2]
        out = self.core.condition_input(name, value, None, value.shape[0], value, None)
        self.cache[name] = (value, key, out)
        return out

    def __call__(self, td):
        inputs = [self.condition(c, td.get(k)) for c, k in self.keys.items()]
        return td.set(keys.EPS, self.core.net(td.get(keys.NOISY_ACTION), td.get(keys.TIMESTEP), *inputs))


class P3FirstLayerTables(P2ConditionCache):
    """Prototype: P2, and the concat-MLP's first layer from a per-timestep table and a per-chunk condition term."""

    def __init__(self, expert, num_train_steps: int):
        super().__init__(expert)
        net = self.net = expert.core.net
        width = net.action_shape[0] * net.action_shape[1]
        weight, self.bias = net.layers[0].weight, net.layers[0].bias
        embed = net.time_embedding.dim
        self.w_action, self.w_time = weight[:, :width], weight[:, width:width + embed]
        self.w_cond = weight[:, width + embed:]
        with torch.no_grad():  # a real one would rebuild these when the parameters' versions change
            self.time_table = net.time_embedding(torch.arange(num_train_steps)) @ self.w_time.T  # [T, H]
        self.terms = {}

    def __call__(self, td):
        x = td.get(keys.NOISY_ACTION)
        (name, key), = self.keys.items()
        value = td.get(key)
        hit = self.terms.get(name)
        if hit is None or hit[0] is not value:
            hit = self.terms[name] = (value, nn.functional.linear(self.condition(name, value), self.w_cond, self.bias))
        net = self.net
        h = net.activation(nn.functional.linear(x.reshape(x.shape[0], -1), self.w_action)
                           + self.time_table[td.get(keys.TIMESTEP)] + hit[1])
        for layer in net.layers[1:]:
            h = net.activation(layer(h))
        return td.set(keys.EPS, net.out(h).reshape(x.shape))


def prototypes(batch: int, steps: int) -> dict:
    """ccdp's DP sampled through each prototype ε module; checks each against ccdp's sample first."""
    torch.manual_seed(0)
    expert, eps = ccdp_dp()
    sampler = DDPMSampler(NoiseSchedule.cosine(steps))
    td = TensorDict({keys.OBSERVATION: torch.rand(batch, OBS_DIM) * 2 - 1}, batch_size=[batch])
    generator = torch.Generator().manual_seed(0)
    modules = {"P1": P1SingleExpert(expert), "P2": P2ConditionCache(expert), "P3": P3FirstLayerTables(expert, steps)}
    with torch.no_grad():
        reference = sampler.sample(eps, td, ACTION_SHAPE, torch.Generator().manual_seed(1))
        for name, module in modules.items():
            out = sampler.sample(module, td, ACTION_SHAPE, torch.Generator().manual_seed(1))
            difference = (out - reference).abs().max().item()
            print(f"      {name} at batch {batch}: " + ("bit-equal to ccdp" if torch.equal(out, reference)
                                                       else f"max |difference| to ccdp {difference:.1e}"))
    return {name: (lambda module=module: sampler.sample(module, td, ACTION_SHAPE, generator))
            for name, module in modules.items()}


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


def best_of(runs: dict, repeats: int) -> dict:
    """Best wall time (s) of each callable; every repeat runs each once, in turn (interleaved)."""
    with torch.no_grad():
        for fn in runs.values():  # warm-up
            fn()
            fn()
        best = {name: float("inf") for name in runs}
        for _ in range(repeats):
            for name, fn in runs.items():
                start = time.perf_counter()
                fn()
                best[name] = min(best[name], time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 100])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--baseline", help="another samplers.py to time as 'ccdp (baseline)'")
    parser.add_argument("--breakdown", action="store_true", help="also time the parts of a ccdp chunk")
    parser.add_argument("--prototypes", action="store_true", help="also time the composer/expert prototypes")
    args = parser.parse_args()
    baseline = load_baseline(args.baseline) if args.baseline else None
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), {args.steps} DDPM steps, best of {args.repeats}, "
          f"ms per chunk")
    names = None
    for batch in args.batches:
        runs = contenders(batch, args.steps, baseline)
        parts = breakdown(batch, args.steps) if args.breakdown else {}
        if args.prototypes:
            runs.update(prototypes(batch, args.steps))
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
        if args.prototypes:
            ratios = [", ".join(f"{n} {ms[n] / ms[peer]:.2f}" for n in ("P1", "P2", "P3")) for peer in PEERS]
            print(f"      prototypes / peer: {ratios[0]}; / peer (ccdp net): {ratios[1]}")
        if parts:
            print("      parts (ms per chunk, each layer including the ones below it): "
                  + ", ".join(f"{n} {ms['part: ' + n]:.2f}" for n in parts))


if __name__ == "__main__":
    main()
