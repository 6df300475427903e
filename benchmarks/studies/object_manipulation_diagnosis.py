"""Where object_manipulation's learned policies lose: the physics, the motor quality, the choice of primitive.

    python benchmarks/studies/object_manipulation_diagnosis.py [RUN ...] [--samples 150]

1. ``replay``: the demonstrator's own plan of every primitive on every mass class (jittered), executed in
   the physics: the success matrix must be the feasibility ladder (one arm: light; two arms: light,
   medium; push: all), i.e. the task and its controller are right.
2. ``noise``: the same plans with N(0, σ²) added to every position coordinate of every waypoint, each
   primitive on the cheapest mass it moves (one arm: light, two arms: medium, push: heavy): how precise
   a policy must be.
3. For each trained RUN: ``samples`` chunks drawn at the attempt's start state (val split; DP* with its
   region set to each primitive in turn), each labelled by the classifier and executed on the cheapest
   mass its primitive moves: the motor success per primitive, with Wilson intervals, the verdicts of
   the failures, the label shares, and the median position error (the largest over the six coordinates,
   per waypoint, in mm) against the nearest demonstrator plan of that primitive.

A policy whose chunks succeed here with probability s per feasible attempt succeeds in the rollout
at most as the ideal policy of its method with that s; what is left is the choice of primitive.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.evaluate.rollout import make_eval_env
from ccdp.evaluate.metrics import wilson_interval
from ccdp.policy.assembly import build_policy
from ccdp.runs.loading import load_run
from ccdp.tasks import object_manipulation as om

CHEAPEST_MASS = {om.ONE_ARM: 0, om.TWO_ARM: 1, om.PUSH: 2}  # the heaviest class each primitive moves


def execute(chunks: np.ndarray, classes: np.ndarray, seed: int = 0) -> tuple[np.ndarray, list[str]]:
    """Run one attempt of each chunk [M, 8, 8] on a cube of class ``classes[m]`` (nominal mass); success, verdicts."""
    env = om.ObjectManipulation(batch_size=len(chunks), seed=seed, split="val", execute=om.ATTEMPT_WAYPOINTS)
    td = env.reset()
    for i, k in enumerate(classes):
        env.scenarios[i] = {"mass_class": int(k), "mass": om.NOMINAL_MASS[int(k)]}
        env.apply_scenario(i, env.scenarios[i])
    td[keys.ACTION] = torch.as_tensor(np.clip(chunks, om.ACTION_LOW, om.ACTION_HIGH), dtype=torch.float32)
    return env.step(td)["next", keys.SUCCESS].reshape(-1).numpy(), list(env.verdicts)


def plans(primitives: np.ndarray, classes: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([om.demonstrator.plan(int(a), om.NOMINAL_MASS[int(k)], rng) for a, k in zip(primitives, classes)])


def replay(n: int) -> None:
    print("1. demonstrator replay, success [mass class x primitive] (", n, "jittered plans each):")
    grid = np.array([(k, a) for k in range(3) for a in range(3) for _ in range(n)])
    success, _ = execute(plans(grid[:, 1], grid[:, 0], 0), grid[:, 0])
    print(success.reshape(3, 3, n).mean(-1).round(2))


def noise(n: int, sigmas=(0.005, 0.01, 0.02)) -> None:
    print("2. plans + N(0, σ²) on every position coordinate, each primitive on the cheapest mass it moves:")
    prims = np.repeat(np.arange(3), n)
    classes = np.array([CHEAPEST_MASS[a] for a in prims])
    rng = np.random.default_rng(1)
    for sigma in sigmas:
        chunk = plans(prims, classes, 2)
        chunk[..., om.POSITION_COLUMNS] += rng.normal(0.0, sigma, chunk[..., om.POSITION_COLUMNS].shape)
        success, _ = execute(chunk, classes)
        print(f"   σ = {1000 * sigma:4.0f} mm:", {om.PRIMITIVES[a]: round(float(success[prims == a].mean()), 2)
                                               for a in range(3)})


@torch.no_grad()
def motor(path: str, n: int) -> None:
    run = load_run(path)
    policy = build_policy(run, seed=7)
    h = run.recipe.horizon
    env = make_eval_env(run.recipe, n, seed=0, split="val")  # with the (empty) failure memory
    td = env.reset()
    present = td.keys(include_nested=True)
    work = TensorDict({k: td.get(k) for k in policy.in_keys if k in present}, batch_size=[n])
    if policy.selector is not None:  # DP*: the region set to each primitive in turn
        work[keys.REGION] = torch.nn.functional.one_hot(torch.arange(n) % 3, 3).float()
    normalized = policy.sampler.sample(policy.eps, work, (h.predict, om.ObjectManipulation.action_dim),
                                       generator=torch.Generator().manual_seed(0))
    chunks = policy.action_normalizer.unnormalize(normalized).numpy()[:, : om.ATTEMPT_WAYPOINTS]
    labels = om.classify_primitive(chunks)
    classes = np.array([CHEAPEST_MASS[int(a)] for a in labels])
    success, verdicts = execute(chunks, classes)
    reference = plans(np.repeat(np.arange(3), 200), np.repeat([0, 1, 2], 200), 3).reshape(3, 200, 8, 8)
    print(f"3. {path} ({run.recipe.method}): {n} chunks at the attempt's start, label shares",
          np.bincount(labels, minlength=3) / n)
    for a in range(3):
        mine = labels == a
        if not mine.any():
            continue
        pos = chunks[mine][..., om.POSITION_COLUMNS]  # [m, 8, 6]
        ref = reference[a][..., om.POSITION_COLUMNS]  # [200, 8, 6]
        nearest = np.abs(pos[:, None] - ref[None]).max(-1).mean(-1).argmin(1)
        error = np.abs(pos - ref[nearest]).max(-1)  # [m, 8]
        ci = wilson_interval(int(success[mine].sum()), int(mine.sum()))
        failed = collections.Counter(v for v, s in zip(np.array(verdicts)[mine], success[mine]) if not s)
        print(f"   {om.PRIMITIVES[a]:8s} n={int(mine.sum()):3d}  motor success {success[mine].mean():.2f} "
              f"[{ci[0]:.2f}, {ci[1]:.2f}]  failures {dict(failed)}  median error per waypoint (mm) "
              f"{np.round(1000 * np.median(error, axis=0)).astype(int).tolist()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*")
    parser.add_argument("--samples", type=int, default=150)
    parser.add_argument("--skip-physics", action="store_true", help="only the trained runs")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if not args.skip_physics:
        replay(10)
        noise(40)
    for path in args.runs:
        motor(path, args.samples)


if __name__ == "__main__":
    main()
