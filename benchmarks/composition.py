"""Cost of one composed ε evaluation relative to one single-expert evaluation.

Graph (the paper's CCDP): prior + state + history + Σ_failures recovery, with the
paper's [256, 512, 1024] MLP experts, at N ∈ {0, 1, 4, 16, 64} failures and
batch 1 and 256. The composer's foreach is one batched call over B × N members;
for comparison the script also times a per-failure Python loop (written here
only). All figures are ratios measured in one run: each repetition times the
single expert, the composed graph and the loop back to back, so that load from
other processes affects them alike (all N of one batch size are timed in the
same repetitions); the table shows medians.

A second table samples ONE action chunk end to end (a ``CCDPPolicy``: every denoising
step of the sampler, DDPM over T = 100 by default, plus un-normalizing and clipping)
with the CCDP graph at N ∈ {0, 1, 2, 4, 8, 16} recorded failures and with DP (one expert
on [observation, history], ``graph: policy``), timed round-robin in the same
repetitions, as ratios CCDP(N) / DP and CCDP(N) / CCDP(0). CCDP comes in three builds:
``separate`` (four networks, as recipes/door_opening/ccdp.yaml), ``shared`` (the four experts
are views of ONE nullable network on [observation, history, failure], as
recipes/reach2d/ccdp_shared.yaml, evaluated fused: prior, state, history and all N recovery
members in one stacked call per step, :mod:`ccdp.composers.fused`) and ``shared, unfused``
(the same views with ``compose(..., fuse=False)``: one call per view). The goal:
shared CCDP at N = 16 ≤ 2× DP at batch 1. Separate networks cannot meet it at batch 1: each
step reads four networks' weights where DP reads one.

    python benchmarks/composition.py [--repeats 30] [--threads 1] [--parts eps sampling] [--clock wall|cpu]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.composers import compose
from ccdp.diffusion import build_sampler, build_schedule
from ccdp.experts import ExpertView, Normalizer, build_expert
from ccdp.policy.policy import CCDPPolicy

HIDDEN = [256, 512, 1024]
GRAPH_FORMULA = "prior + state − prior + history − prior + Σ_failures (recovery − prior)"
GRAPH = {
    "base": "prior",
    "terms": [
        {"expert": "state", "weight": 1.0},
        {"expert": "history", "weight": 1.0},
        {"expert": "recovery", "foreach": "failures", "weight": 1.0},
    ],
}


def build(action_shape, obs_dim, history_dim, device):
    z_dim = action_shape[0] * action_shape[1]  # key feature: the failed action chunk
    shapes = {"observation": (obs_dim,), "history": (history_dim,), "failure": (z_dim,)}
    torch.manual_seed(0)
    experts = {
        name: build_expert({"type": "mlp", "conditions": conditions, "hidden": HIDDEN}, action_shape=action_shape,
                           condition_shapes=shapes, name=name).to(device).eval()
        for name, conditions in [("prior", []), ("state", ["observation"]), ("history", ["history"]),
                                 ("recovery", ["failure"]), ("policy", ["observation", "history"])]
    }
    return experts, z_dim


def build_shared(action_shape, obs_dim, history_dim, device) -> dict:
    """prior, state, history, recovery as views of ONE nullable network (recipes/reach2d/ccdp_shared.yaml's layout)."""
    z_dim = action_shape[0] * action_shape[1]
    shapes = {"observation": (obs_dim,), "history": (history_dim,), "failure": (z_dim,)}
    torch.manual_seed(0)
    net = build_expert({"type": "mlp", "conditions": ["observation", "history", "failure"], "hidden": HIDDEN,
                        "condition_dropout": 0.2}, action_shape=action_shape, condition_shapes=shapes,
                       name="net").to(device).eval()
    return {name: ExpertView(net, conditions, name=name) for name, conditions in
            [("prior", []), ("state", ["observation"]), ("history", ["history"]), ("recovery", ["failure"])]}


def make_td(batch, n_failures, action_shape, obs_dim, history_dim, z_dim, device):
    gen = torch.Generator().manual_seed(batch * 1000 + n_failures)
    return TensorDict(
        {
            keys.NOISY_ACTION: torch.randn(batch, *action_shape, generator=gen),
            keys.TIMESTEP: torch.randint(0, 100, (batch,), generator=gen),
            keys.OBSERVATION: torch.randn(batch, obs_dim, generator=gen),
            keys.HISTORY: torch.randn(batch, history_dim, generator=gen),
            keys.FAILURES: {
                "features": torch.randn(batch, n_failures, z_dim, generator=gen),
                "mask": torch.ones(batch, n_failures, dtype=torch.bool),
            },
        },
        batch_size=[batch],
    ).to(device)


def loop_eps(experts, td):
    """The same ε with a Python loop over failures: one recovery call per failure slot."""
    noisy, t = td[keys.NOISY_ACTION], td[keys.TIMESTEP]
    conditions = {"observation": td[keys.OBSERVATION], "history": td[keys.HISTORY]}
    base = experts["prior"].predict(noisy, t, conditions)
    out = base + (experts["state"].predict(noisy, t, conditions) - base)
    out = out + (experts["history"].predict(noisy, t, conditions) - base)
    features, mask = td[keys.FAILURE_FEATURES], td[keys.FAILURE_MASK]
    for i in range(features.shape[1]):
        diff = experts["recovery"].predict(noisy, t, {"failure": features[:, i]}) - base
        out = out + torch.where(mask[:, i, None, None], diff, 0.0)
    return out


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
clock = time.perf_counter  # set by --clock


def timed(fn, device) -> float:
    sync(device)
    start = clock()
    fn()
    sync(device)
    return clock() - start


def measure_round_robin(fns: dict, repeats: int, warmup: int, budget_s: float, device) -> dict:
    """Median seconds of each fn, timing all of them back to back in every repetition."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times = {name: [] for name in fns}
    start = time.perf_counter()
    for r in range(repeats):
        for name, fn in fns.items():
            times[name].append(timed(fn, device))
        if r >= 2 and time.perf_counter() - start > budget_s:
            break
    return {name: statistics.median(values) for name, values in times.items()}


def make_policy(graph, experts, action_shape, sampler_spec: dict, device, fuse: bool = True) -> CCDPPolicy:
    """The rollout's policy over ``graph``: sampler + composed ε + un-normalizing and clipping."""
    schedule = build_schedule({"schedule": "cosine", "steps": 100}).to(device)
    sampler = build_sampler(sampler_spec, schedule)
    L, D = action_shape
    return CCDPPolicy(compose(graph, experts, fuse=fuse).to(device), sampler, Normalizer(D).to(device), predict=L, execute=L,
                      action_low=[-1.0] * D, action_high=[1.0] * D, seed=0).to(device)


def sampling_table(experts, args, action_shape, z_dim, device) -> None:
    """One action chunk per call, CCDP (separate, shared fused, shared unfused) at each N vs DP, round-robin."""
    sampler_spec = {"type": args.sampler, **({"steps": args.sampler_steps} if args.sampler == "ddim" else {})}
    shared = build_shared(action_shape, args.obs_dim, args.history_dim, device)
    builds = {"separate": make_policy(GRAPH, experts, action_shape, sampler_spec, device),
              "shared": make_policy(GRAPH, shared, action_shape, sampler_spec, device),
              "shared, unfused": make_policy(GRAPH, shared, action_shape, sampler_spec, device, fuse=False)}
    builds = {name: policy for name, policy in builds.items() if name in args.builds}
    dp = make_policy("policy", experts, action_shape, sampler_spec, device)
    steps = len(dp.sampler.timesteps())
    print(f"\nsampling one action chunk: {args.sampler} ({steps} denoising steps), CCDPPolicy "
          f"(CCDP: {GRAPH_FORMULA};  DP: {dp.eps.formula()}); medians, ratios from the same repetitions")
    rows = {}
    with torch.no_grad():
        for batch in args.sample_batches:
            tds = {n: make_td(batch, n, action_shape, args.obs_dim, args.history_dim, z_dim, device)
                   for n in args.sample_failures}
            fns = {"dp": lambda td=tds[args.sample_failures[0]]: dp(td.clone())}
            for name, policy in builds.items():
                for n, td in tds.items():
                    fns[name, n] = lambda td=td, policy=policy: policy(td.clone())
            medians = measure_round_robin(fns, args.sample_repeats, 1, args.budget, device)
            for n in args.sample_failures:
                rows[batch, n] = (medians["dp"], {name: medians[name, n] for name in builds})
    header = (f"{'batch':>5} {'N':>4} | {'DP ms':>8} | " + " | ".join(f"{name + ' ms':>19} {'/DP':>6}" for name in builds))
    print(header)
    print("-" * len(header))
    for (batch, n), (t_dp, times) in rows.items():
        print(f"{batch:>5} {n:>4} | {t_dp * 1e3:>8.2f} | "
              + " | ".join(f"{times[name] * 1e3:>19.2f} {times[name] / t_dp:>5.2f}x" for name in builds))
    if "shared" in builds and (1, 16) in rows:
        ratio = rows[1, 16][1]["shared"] / rows[1, 16][0]
        print(f"\nshared CCDP at N = 16, batch 1: {ratio:.2f}x DP ({'meets' if ratio <= 2.0 else 'MISSES'} the goal of ≤ 2.00x)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=30, help="timed repetitions per case (median taken)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed calls per case first")
    parser.add_argument("--budget", type=float, default=60.0,
                        help="seconds at most per batch size (at least 3 repeats)")
    parser.add_argument("--failures", type=int, nargs="+", default=[0, 1, 4, 16, 64], help="N values")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 256], help="batch sizes")
    parser.add_argument("--action-shape", type=int, nargs=2, default=[8, 2], metavar=("L", "D"))
    parser.add_argument("--obs-dim", type=int, default=10)
    parser.add_argument("--history-dim", type=int, default=24)
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (e.g. 1)")
    parser.add_argument("--clock", choices=list(CLOCKS), default="wall",
                        help="wall (perf_counter) or cpu (this thread's CPU time, for a loaded machine; CPU only)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--parts", nargs="+", choices=["eps", "sampling"], default=["eps", "sampling"],
                        help="which tables: one ε evaluation, and/or sampling one action chunk")
    parser.add_argument("--sample-failures", type=int, nargs="+", default=[0, 1, 2, 4, 8, 16],
                        help="N values for the sampling table")
    parser.add_argument("--sample-batches", type=int, nargs="+", default=[1], help="batch sizes (chunks per call)")
    parser.add_argument("--sample-repeats", type=int, default=10, help="timed repetitions per sampling case")
    parser.add_argument("--sampler", choices=["ddpm", "ddim"], default="ddpm")
    parser.add_argument("--builds", nargs="+", choices=["separate", "shared", "shared, unfused"],
                        default=["separate", "shared", "shared, unfused"], help="CCDP builds in the sampling table")
    parser.add_argument("--sampler-steps", type=int, default=10, help="DDIM steps (with --sampler ddim)")
    args = parser.parse_args(argv)
    global clock
    clock = CLOCKS[args.clock]

    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    action_shape = tuple(args.action_shape)
    experts, z_dim = build(action_shape, args.obs_dim, args.history_dim, device)
    composed = compose(GRAPH, experts).to(device)
    single = experts["state"]
    print(f"ccdp composition benchmark: MLP experts {HIDDEN}, action chunk {action_shape}, z dim {z_dim}, "
          f"device {device}, threads {torch.get_num_threads()}, torch {torch.__version__}, {args.clock} clock")
    print(f"graph: {composed.formula()}")
    if "eps" in args.parts:
        eps_tables(experts, composed, single, args, action_shape, z_dim, device)
    if "sampling" in args.parts:
        sampling_table(experts, args, action_shape, z_dim, device)


def eps_tables(experts, composed, single, args, action_shape, z_dim, device) -> None:
    """The cost of one composed ε evaluation (vs one expert and vs a per-failure loop), and where it goes."""
    print("ratio = time of one ε evaluation / time of one single-expert (state) evaluation; medians\n")

    results = {}
    with torch.no_grad():
        for batch in args.batches:
            tds = {n: make_td(batch, n, action_shape, args.obs_dim, args.history_dim, z_dim, device)
                   for n in args.failures}
            fns = {"single": lambda td=tds[args.failures[0]]: single(td)}
            for n, td in tds.items():
                torch.testing.assert_close(composed.eps_from(td), loop_eps(experts, td), atol=1e-4, rtol=1e-4)
                fns[n, "composed"] = lambda td=td: composed(td)
                fns[n, "loop"] = lambda td=td: loop_eps(experts, td)
            medians = measure_round_robin(fns, args.repeats, args.warmup, args.budget, device)
            for n in args.failures:
                results[batch, n] = {"single": medians["single"], "composed": medians[n, "composed"],
                                     "loop": medians[n, "loop"]}

    header = f"{'batch':>5} {'N':>4} | {'single ms':>9} | {'composed':>8} {'loop':>8} | {'composed ms':>11} {'loop ms':>9}"
    print(header)
    print("-" * len(header))
    for (batch, n), r in results.items():
        print(f"{batch:>5} {n:>4} | {r['single'] * 1e3:>9.3f} | {r['composed'] / r['single']:>7.2f}x "
              f"{r['loop'] / r['single']:>7.2f}x | {r['composed'] * 1e3:>11.3f} {r['loop'] * 1e3:>9.3f}")
    print()
    for batch in args.batches:
        if (batch, 1) in results and (batch, 16) in results:
            c = results[batch, 16]["composed"] / results[batch, 1]["composed"]
            lp = results[batch, 16]["loop"] / results[batch, 1]["loop"]
            verdict = "meets" if c <= 2.0 or batch != 1 else "MISSES"
            goal = f"  ({verdict} the goal ≤ 2.00x)" if batch == 1 else ""
            print(f"batch {batch:>3}: N=16 / N=1 = {c:.2f}x composed, {lp:.2f}x loop{goal}")

    print("\nwhere the time goes: the composed ε against the sum of its experts' bare calls (Expert.predict: prior,"
          " state, history, and one recovery call on the B·N failure rows when N > 0), timed round-robin, medians")
    with torch.no_grad():
        for batch in args.batches:
            for n in (0, 16):
                td = make_td(batch, n, action_shape, args.obs_dim, args.history_dim, z_dim, device)
                noisy, t = td[keys.NOISY_ACTION], td[keys.TIMESTEP]
                cond = {"observation": td[keys.OBSERVATION], "history": td[keys.HISTORY]}
                members = td[keys.FAILURE_FEATURES].flatten(0, 1)
                noisy_m, t_m = noisy.repeat_interleave(n, 0), t.repeat_interleave(n, 0)
                fns = {"composed": lambda td=td: composed(td),
                       "prior+state+history": lambda noisy=noisy, t=t, cond=cond: [
                           experts[e].predict(noisy, t, cond) for e in ("prior", "state", "history")]}
                if n:
                    fns["recovery foreach call"] = lambda a=noisy_m, k=t_m, m=members: experts["recovery"].predict(
                        a, k, {"failure": m})
                parts = measure_round_robin(fns, args.repeats, args.warmup, args.budget, device)
                total = parts["composed"]
                others, foreach = parts["prior+state+history"], parts.get("recovery foreach call", 0.0)
                bare = others + foreach
                ratio = total / bare
                verdict = "meets" if ratio <= 1.3 else "MISSES"
                print(f"batch {batch:>3}, N = {n:>2}: composed {total * 1e3:.3f} ms = {ratio:.2f}x the bare calls "
                      f"{bare * 1e3:.3f} ms (3 experts {others * 1e3:.3f} + recovery on {batch * n} rows "
                      f"{foreach * 1e3:.3f}); composition's own share {max(total - bare, 0.0) / total:.0%}"
                      f"  ({verdict} the goal ≤ 1.30x)")

if __name__ == "__main__":
    main()
