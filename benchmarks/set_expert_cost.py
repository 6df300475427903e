"""What the set-conditioned recovery expert costs per training step, beside the state expert it composes with.

Times one training step (forward, denoising loss, backward, Adam) of BP's ``set_mlp`` recovery expert
(``recipes/button_pressing/ccdp.yaml``: a memory of 30 slots, φ of width 128, trunk [256]×3, batch 1 024) at
the training sets' mean fill (sets of 1 … 24 failures drawn uniformly, 12.4 filled slots on average) and at a
full memory, and the state expert (``mlp``, [256]×3) on the same batch, in one run, and prints the ratios.
φ runs on the filled slots only, so its cost follows the fill. The last two rows are BP's quick recipe (SiLU,
φ of width 64) beside the same expert with φ of width 128, at the mean fill.

    python benchmarks/set_expert_cost.py                 # one torch thread unless OMP_NUM_THREADS says otherwise
    python benchmarks/set_expert_cost.py --repeats 50
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from ccdp.experts import build_expert

SLOTS, SET_SIZE, BATCH = 30, 24, 1024
ACTION, OBS = (1, 2), 2  # BP: one 2-D press; the observation is the panel's offset


def step_time(net, inputs, repeats: int) -> float:
    """Seconds per training step of ``net(*inputs)`` against a zero target."""
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)

    def step():
        loss = net(*inputs).square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    for _ in range(3):
        step()
    start = time.perf_counter()
    for _ in range(repeats):
        step()
    return (time.perf_counter() - start) / repeats


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=20, help="timed training steps per row (default 20)")
    args = parser.parse_args(argv)
    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    shapes = {"failure_set": (SLOTS * ACTION[1],), "failure_set_mask": (SLOTS,), "observation": (OBS,)}
    recovery = build_expert({"type": "set_mlp", "conditions": ["failure_set"], "hidden": [256, 256, 256],
                             "set_hidden": 128}, action_shape=ACTION, condition_shapes=shapes).core.net
    state = build_expert({"type": "mlp", "conditions": ["observation"], "hidden": [256, 256, 256]},
                         action_shape=ACTION, condition_shapes=shapes).core.net
    a = torch.randn(BATCH, *ACTION, generator=g)
    t = torch.randint(0, 100, (BATCH,), generator=g)
    members = torch.randn(BATCH, SLOTS * ACTION[1], generator=g)
    sizes = torch.randint(1, SET_SIZE + 1, (BATCH, 1), generator=g)
    mean_fill = (torch.arange(SLOTS) < sizes).float()
    full = torch.ones(BATCH, SLOTS)
    rows = {
        "state expert (mlp)": step_time(state, (a, t, torch.randn(BATCH, OBS, generator=g)), args.repeats),
        f"set expert, mean fill {mean_fill.sum(1).mean():.1f}/{SLOTS}": step_time(recovery, (a, t, members, mean_fill),
                                                                                  args.repeats),
        f"set expert, full memory {SLOTS}/{SLOTS}": step_time(recovery, (a, t, members, full), args.repeats),
    }
    quick = {"type": "set_mlp", "conditions": ["failure_set"], "hidden": [256, 256, 256], "activation": "silu"}
    for width in (128, 64):
        net = build_expert({**quick, "set_hidden": width}, action_shape=ACTION, condition_shapes=shapes).core.net
        rows[f"quick (silu), set_hidden {width}, mean fill"] = step_time(net, (a, t, members, mean_fill), args.repeats)
    base = rows["state expert (mlp)"]
    print(f"training step, batch {BATCH}, {torch.get_num_threads()} torch thread(s), {args.repeats} steps per row")
    for name, seconds in rows.items():
        print(f"  {name:38s} {1000 * seconds:8.1f} ms   {seconds / base:5.1f}x the state expert")
    narrow, wide = rows["quick (silu), set_hidden 64, mean fill"], rows["quick (silu), set_hidden 128, mean fill"]
    print(f"  quick set expert, set_hidden 64 / 128: {narrow / wide:.2f}")


if __name__ == "__main__":
    main()
