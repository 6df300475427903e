"""Why do the learned bartender policies fail? Measurements that separate the parts.

1. Ideal policies through the real env (no learning): what each method's *information* allows.
   - ``demonstrator``: the privileged scripted demonstrator (sees the levels): must succeed 100 %.
   - ``ideal_dp``: reads only x_t and h_t (H = 2): pours into the cup after the one its history shows
     (cup 0 when the history is the rest pose), as the demonstrations do.
   - ``ideal_ccdp``: reads x_t and the memory of fills: the nearest cup with no recorded landing point on it.
   - ``ideal_dp_star``: a uniformly random cup with no recorded landing point on it (DP*'s selector).
   Each pours at the cup's centre minus the measured stream throw (``pour_offset``), without jitter.
2. Learned runs (``--runs RUN ...``): on val scenarios, the verdicts of every attempt, the first pour's
   pour-point error against the demonstrator's aim (bias of the network: DDIM η = 0 vs DDPM), and the fill
   rate per attempt index.

    python benchmarks/studies/bartender_diagnosis.py [--episodes 100] [--runs runs/bt/dp runs/bt/ccdp ...]
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
import torch
from torchrl.envs import TransformedEnv

import ccdp.tasks.bartender as bt
from ccdp import keys
from ccdp.evaluate.rollout import make_eval_env, policy_seed
from ccdp.evaluate.metrics import wilson_interval
from ccdp.policy.memory import FailureMemory
from ccdp.tasks.demonstrator import ScriptedDemonstrator

COVER = 0.06  # m: a recorded landing point this close to a cup's centre marks it filled


def pour_at(cups: np.ndarray, choice: list[int]) -> torch.Tensor:
    """[B, 4, 3] pours into cup ``choice[b]`` of every scene."""
    return torch.as_tensor(np.stack([bt.pour_waypoints(cups[b, c] - bt.pour_offset()) for b, c in enumerate(choice)]),
                           dtype=torch.float32)


def open_cups(td, b: int, cups: np.ndarray) -> list[int]:
    feats, mask = td[keys.FAILURE_FEATURES][b].numpy(), td[keys.FAILURE_MASK][b].numpy()
    landed = feats[mask]
    return [k for k in range(bt.NUM_CUPS) if not len(landed) or np.linalg.norm(landed - cups[k], axis=1).min() > COVER]


def ideal(kind: str, rng: np.random.Generator):
    def policy(td):
        obs = td[keys.OBSERVATION].numpy()
        cups = obs[:, 3:].reshape(len(obs), bt.NUM_CUPS, 2)
        choice = []
        for b in range(len(obs)):
            if kind == "ideal_dp":
                last = td[keys.HISTORY][b].numpy()[2 * 3:].reshape(2, -1)[-1, :2]  # the hand after the last waypoint
                at = np.linalg.norm(cups[b] - bt.pour_offset() - last, axis=1)
                choice.append(0 if np.allclose(last, bt.SERVE_XY) else min(int(at.argmin()) + 1, bt.NUM_CUPS - 1))
            else:
                free = open_cups(td, b, cups[b]) or list(range(bt.NUM_CUPS))
                choice.append(free[0] if kind == "ideal_ccdp" else int(rng.choice(free)))
        td[keys.ACTION] = pour_at(cups, choice)
        return td
    return policy


def rollout(env, policy, budget: int) -> dict:
    base = env.base_env if isinstance(env, TransformedEnv) else env
    B = base.batch_size[0]
    td = env.reset()
    alive, success, implicit_counted, implicit_ok = (np.ones(B, bool), np.zeros(B, bool), np.zeros(B, bool),
                                                     np.ones(B, bool))
    verdicts = collections.Counter()
    for _ in range(budget):
        td = policy(td)
        nxt = env.step(td)["next"]
        counts = nxt[keys.IMPLICIT_COUNTS].reshape(-1).numpy() & alive
        implicit_counted |= counts
        implicit_ok &= ~counts | nxt[keys.IMPLICIT_OK].reshape(-1).numpy()
        for b in np.flatnonzero(alive):
            verdicts[base.last_pour[b].verdict] += 1
        success |= nxt[keys.SUCCESS].reshape(-1).numpy() & alive
        alive &= ~nxt["done"].reshape(-1).numpy()
        td = nxt
    ok = int((implicit_ok & implicit_counted).sum())
    return {"success": int(success.sum()), "episodes": B, "implicit": ok, "implicit_of": int(implicit_counted.sum()),
            "verdicts": dict(verdicts)}


def show(name: str, r: dict) -> None:
    lo, hi = wilson_interval(r["success"], r["episodes"])
    imp = r["implicit"] / max(r["implicit_of"], 1)
    print(f"{name:<16} success {r['success'] / r['episodes']:.2f} [{lo:.2f}, {hi:.2f}]  implicit {imp:.2f} "
          f"({r['implicit']}/{r['implicit_of']})  verdicts {r['verdicts']}", flush=True)


def ideal_policies(episodes: int) -> None:
    budget = bt.Bartender.default_budget
    env = bt.Bartender(batch_size=episodes, seed=0, split="val")
    show("demonstrator", rollout(env, ScriptedDemonstrator(env), budget))
    for kind in ("ideal_dp", "ideal_ccdp", "ideal_dp_star"):
        env = TransformedEnv(bt.Bartender(batch_size=episodes, seed=0, split="val"),
                             FailureMemory("final_state", 2, 8, records="subgoal"))
        show(kind, rollout(env, ideal(kind, np.random.default_rng(0)), budget))


def learned(path: str, episodes: int) -> None:
    from ccdp.diffusion import build_sampler, build_schedule
    from ccdp.policy.assembly import build_policy
    from ccdp.runs.loading import load_run

    run = load_run(path)
    for sampler in (run.recipe.sampler, {"type": "ddim", "steps": 25, "eta": 0.0}):
        policy = build_policy(run, seed=policy_seed(0, "val"))
        policy.sampler = build_sampler(sampler, build_schedule(run.recipe.diffusion))
        env = make_eval_env(run.recipe, episodes, seed=0, split="val")
        probe = policy(env.reset())
        cups = np.stack([env.base_env.cups(b) for b in range(episodes)])
        error = np.linalg.norm(probe[keys.ACTION_CHUNK].numpy()[:, :4, :2].mean(1) - (cups[:, 0] - bt.pour_offset()),
                               axis=1)
        env = make_eval_env(run.recipe, episodes, seed=0, split="val")
        policy.reseed(policy_seed(0, "val"))
        r = rollout(env, policy, int(run.recipe.eval["max_attempts"]))
        show(f"{run.recipe.method} [{sampler['type']}]", r)
        print(f"{'':<16} first pour: aim error median {np.median(error):.3f} m, p90 {np.quantile(error, 0.9):.3f} m "
              f"(the opening's radius is {bt.OPENING_RADIUS} m)", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--runs", nargs="*", default=[])
    args = parser.parse_args()
    torch.set_num_threads(1)
    ideal_policies(args.episodes)
    for path in args.runs:
        learned(path, args.episodes)


if __name__ == "__main__":
    main()
