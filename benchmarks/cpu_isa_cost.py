"""What ccdp's AVX2 cap on oneDNN costs: object packing's quick state expert (a temporal UNet) per training step,
capped (``DNNL_MAX_CPU_ISA=AVX2``, what importing ccdp sets) and uncapped (``ALL``), in one run.

oneDNN runs torch's CPU convolutions and reads its cap once, at the first convolution, so each setting is
timed in its own subprocess. The last line says whether one training step's loss has the same bits under
both: on a CPU without AVX-512 the two settings run the same kernels, and the ratio is about 1.

    python benchmarks/cpu_isa_cost.py                 # one torch thread unless OMP_NUM_THREADS says otherwise
    python benchmarks/cpu_isa_cost.py --repeats 100
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

RECIPE = "recipes/object_packing/dp.yaml"


def step_time(repeats: int) -> tuple[float, str]:
    """In this process: (seconds per training step, the first step's loss as hex) of the quick state expert."""
    import time
    from pathlib import Path

    import torch

    from ccdp.config.load import load_recipe
    from ccdp.experts import build_expert

    recipe = load_recipe(Path(__file__).parents[1] / RECIPE, quick=True)
    spec, batch = recipe.experts["state"], int(recipe.train_for("state")["batch_size"])
    h = recipe.horizon
    obs = recipe.plan.task.conditions(h.history, h.predict)["observation"]
    torch.manual_seed(0)
    net = build_expert(spec, action_shape=recipe.action_shape, condition_shapes={"observation": (obs,)}).core.net
    g = torch.Generator().manual_seed(0)
    a, o = torch.randn(batch, *recipe.action_shape, generator=g), torch.randn(batch, obs, generator=g)
    t = torch.randint(0, 100, (batch,), generator=g)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)

    def step() -> float:
        loss = net(a, t, o).square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return loss.item()

    first = step()
    for _ in range(2):
        step()
    start = time.perf_counter()
    for _ in range(repeats):
        step()
    return (time.perf_counter() - start) / repeats, float(first).hex()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=50, help="timed training steps per setting (default 50)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        import torch
        if "OMP_NUM_THREADS" not in os.environ:
            torch.set_num_threads(1)
        seconds, loss = step_time(args.repeats)
        print(seconds, loss)
        return
    rows = {}
    for isa in ("AVX2", "ALL"):
        env = {k: v for k, v in os.environ.items() if k != "ONEDNN_MAX_CPU_ISA"}
        done = subprocess.run([sys.executable, __file__, "--child", "--repeats", str(args.repeats)],
                              env={**env, "DNNL_MAX_CPU_ISA": isa}, capture_output=True, text=True, check=True)
        seconds, loss = done.stdout.split()
        rows[isa] = (float(seconds), loss)
    print(f"object packing's quick state expert (UNet), one training step, {args.repeats} steps per setting")
    for isa, (seconds, _) in rows.items():
        print(f"  DNNL_MAX_CPU_ISA={isa:5s} {1000 * seconds:8.1f} ms")
    print(f"  capped / uncapped: {rows['AVX2'][0] / rows['ALL'][0]:.2f}")
    same = rows["AVX2"][1] == rows["ALL"][1]
    print(f"  first step's loss: {'the same bits' if same else 'different bits'} under both")


if __name__ == "__main__":
    main()
