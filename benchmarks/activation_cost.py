"""What an expert's activation costs per training step and per sampling call on the CPU: Mish against SiLU.

Mish, x·tanh(softplus(x)), is three elementwise passes in PyTorch's CPU kernels (softplus and tanh the slow
ones); SiLU, x·sigmoid(x), is one fused, vectorized op. Times, for the quick reproduction's expert shapes, one
training step (forward, ε-MSE, backward, AdamW) and one no-grad forward (a sampling call) of the same network
built with ``activation: mish`` and ``activation: silu``, interleaved (each repeat times every row once, in
turn), best of ``--repeats``, and prints each activation's time and the ratio silu / mish:

* ``bp state``: button pressing's state expert, ``mlp`` [256]×3 on a 2-D observation, one 2-D press, batch 1 024;
* ``bp recovery``: its ``set_mlp`` recovery expert, 30 slots filled with 1 … 24 failures, φ 128, batch 1 024;
* ``op prior``: object packing's quick ``unet`` (down_dims [32, 64], kernel 3), chunks of 8 × 3, batch 256;
* ``op recovery``: its ``set_mlp`` recovery expert, trunk [256, 512, 1024], φ 64, 8 slots of (x, y), batch 256.

    python benchmarks/activation_cost.py                 # one torch thread unless OMP_NUM_THREADS says otherwise
    python benchmarks/activation_cost.py --repeats 30
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from ccdp.experts import build_expert

ACTIVATIONS = ("mish", "silu")


def rows() -> dict[str, tuple[dict, tuple, dict, int]]:
    """name -> (expert spec, action shape, condition shapes, batch)."""
    bp_set = {"failure_set": (30 * 2,), "failure_set_mask": (30,), "observation": (2,)}
    op_set = {"failure_set": (8 * 2,), "failure_set_mask": (8,), "observation": (6,)}
    return {
        "bp state": ({"type": "mlp", "conditions": ["observation"], "hidden": [256, 256, 256]}, (1, 2), bp_set, 1024),
        "bp recovery": ({"type": "set_mlp", "conditions": ["failure_set"], "hidden": [256, 256, 256],
                         "set_hidden": 128}, (1, 2), bp_set, 1024),
        "op prior": ({"type": "unet", "conditions": [], "down_dims": [32, 64], "kernel_size": 3}, (8, 3), op_set, 256),
        "op recovery": ({"type": "set_mlp", "conditions": ["failure_set"], "hidden": [256, 512, 1024],
                         "set_hidden": 64}, (8, 3), op_set, 256),
    }


def inputs_for(spec: dict, action_shape: tuple, shapes: dict, batch: int, g: torch.Generator) -> tuple:
    """The net's positional inputs: the noisy chunk, the timesteps, then its conditions (a set with a random fill)."""
    a = torch.randn(batch, *action_shape, generator=g)
    t = torch.randint(0, 100, (batch,), generator=g)
    if spec["type"] != "set_mlp":
        return (a, t, *[torch.randn(batch, *shapes[c], generator=g) for c in spec["conditions"]])
    slots = shapes["failure_set_mask"][0]
    sizes = torch.randint(1, min(24, slots) + 1, (batch, 1), generator=g)
    mask = (torch.arange(slots) < sizes).float()
    return a, t, torch.randn(batch, *shapes["failure_set"], generator=g), mask


def timers(net: torch.nn.Module, inputs: tuple):
    """(one training step, one no-grad forward), each a callable that returns its seconds."""
    optimizer = torch.optim.AdamW(net.parameters(), lr=1e-4)
    target = torch.zeros_like(inputs[0])

    def train() -> float:
        start = time.perf_counter()
        loss = torch.nn.functional.mse_loss(net(*inputs), target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return time.perf_counter() - start

    def forward() -> float:
        with torch.no_grad():
            start = time.perf_counter()
            net(*inputs)
            return time.perf_counter() - start

    return train, forward


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=20, help="timed calls per row, the best kept (default 20)")
    args = parser.parse_args(argv)
    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    cases = {}
    for name, (spec, action_shape, shapes, batch) in rows().items():
        inputs = inputs_for(spec, action_shape, shapes, batch, g)
        for activation in ACTIVATIONS:
            net = build_expert({**spec, "activation": activation}, action_shape=action_shape,
                               condition_shapes=shapes).core.net
            cases[name, activation] = timers(net, inputs)
    best = {key: [float("inf"), float("inf")] for key in cases}
    for _ in range(3):  # warm-up
        for train, forward in cases.values():
            train(), forward()
    for _ in range(args.repeats):
        for key, (train, forward) in cases.items():
            best[key][0] = min(best[key][0], train())
            best[key][1] = min(best[key][1], forward())
    print(f"best of {args.repeats}, {torch.get_num_threads()} torch thread(s)")
    print(f"  {'expert':12s} {'train mish':>11s} {'train silu':>11s} {'ratio':>6s}   {'fwd mish':>9s} {'fwd silu':>9s} {'ratio':>6s}")
    for name in rows():
        (tm, fm), (ts, fs) = best[name, "mish"], best[name, "silu"]
        print(f"  {name:12s} {1e3 * tm:8.2f} ms {1e3 * ts:8.2f} ms {ts / tm:6.2f}   "
              f"{1e3 * fm:6.2f} ms {1e3 * fs:6.2f} ms {fs / fm:6.2f}")


if __name__ == "__main__":
    main()
