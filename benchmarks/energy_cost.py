"""What the energy parameterization costs: ε = ∇_a E needs a backward pass per sampling step and a
double backward per training step. Times the ε-parameterized MLP and its energy twin (same net, same
sizes), in one run, and prints the ratios.

    python benchmarks/energy_cost.py                 # the reach2d and door-opening sizes
    python benchmarks/energy_cost.py --repeats 50
"""

from __future__ import annotations

import argparse
import time

import torch

from ccdp.experts import build_expert

SIZES = {  # name: (hidden, action shape (L, D), observation width) as in the recipes
    "reach2d [128]x3": ([128, 128, 128], (1, 2), 2),
    "door_opening [256,512,1024]": ([256, 512, 1024], (8, 3), 9),
}


def expert(hidden, action_shape, obs, parameterization):
    torch.manual_seed(0)
    return build_expert({"type": "mlp", "conditions": ["observation"], "hidden": hidden,
                         "parameterization": parameterization},
                        action_shape=action_shape, condition_shapes={"observation": (obs,)})


def per_call(fn, repeats: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats * 1e3


def sample_step(net, batch, action_shape, obs):
    a, c, t = torch.randn(batch, *action_shape), torch.randn(batch, obs), torch.full((batch,), 50)

    def call():
        with torch.no_grad():
            net(a, t, c)
    return call


def train_step(net, batch, action_shape, obs):
    a, c, t = torch.randn(batch, *action_shape), torch.randn(batch, obs), torch.randint(0, 100, (batch,))
    noise = torch.randn_like(a)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)

    def call():
        loss = torch.nn.functional.mse_loss(net(a, t, c), noise)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return call


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"{'net':30s} {'what':22s} {'eps ms':>8s} {'energy ms':>10s} {'ratio':>6s}")
    for name, (hidden, shape, obs) in SIZES.items():
        eps_net = expert(hidden, shape, obs, "eps").net
        energy_net = expert(hidden, shape, obs, "energy").net
        for what, make, batch in (("sampling step, B=1", sample_step, 1), ("sampling step, B=100", sample_step, 100),
                                  ("training step, B=256", train_step, 256)):
            t_eps = per_call(make(eps_net, batch, shape, obs), args.repeats)
            t_energy = per_call(make(energy_net, batch, shape, obs), args.repeats)
            print(f"{name:30s} {what:22s} {t_eps:8.2f} {t_energy:10.2f} {t_energy / t_eps:6.2f}")


if __name__ == "__main__":
    main()
