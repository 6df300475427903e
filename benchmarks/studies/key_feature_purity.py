"""What a learned key feature separates, against the hand-given one, for trained ``feature: learned`` runs.

For each run (a ``ccdp train recipes/TASK/ccdp_learned.yaml`` folder) and its demonstrations:

- **purity**: nearest-mode purity on held-out demonstrations (the ``demo`` stream's episodes after the training
  ones): the share whose nearest training demonstration in feature space has the same hidden mode label
  (which basket, mechanism, primitive, cup). The encoder never sees the labels. Printed for the learned
  feature, the raw action chunk and the task's hand-given feature (``recipes/TASK/ccdp.yaml``).
- **agreement**: on the recovery synthesis's own candidate actions (the run's prior and state experts, its
  ``data`` section, one seed), the share of same-state pairs on which the learned feature's far / near
  decision (‖Δz‖² > δ_z, the run's δ_z) equals the hand-given feature's (its recipe's δ_z), and the share
  of pairs each calls far. This is the decision the synthesis makes.

    python benchmarks/studies/key_feature_purity.py RUN [RUN ...] --demos DEMOS_DIR [--demos DEMOS_DIR ...] [--sweep]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from ccdp import keys
from ccdp.config.load import load_recipe
from ccdp.demos.dataset import load_demos, record_demos
from ccdp.runs.loading import load_run
from ccdp.tasks.key_features import feature_normalizer, synthetic_key_feature
from ccdp.train.recovery import candidate_actions, squared_distances

ROOT = Path(__file__).resolve().parents[2]
HELDOUT = 60
SWEEP = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)  # multiples of the run's δ_z for --sweep


def purity(train_z: torch.Tensor, train_mode: torch.Tensor, test_z: torch.Tensor, test_mode: torch.Tensor) -> float:
    nearest = torch.cdist(test_z.double(), train_z.double()).argmin(1)
    return float((train_mode[nearest] == test_mode).float().mean())


def study(run_dir: Path, demos_dir: Path, seed: int = 0) -> dict:
    run = load_run(run_dir)
    recipe, norms = run.recipe, run.normalizers
    hand_recipe = load_recipe(ROOT / "recipes" / recipe.task / "ccdp.yaml", quick=True)
    hand, hand_delta = hand_recipe.failures["feature"], float(hand_recipe.failures["delta_z"])
    demos, meta = load_demos(demos_dir)
    heldout, _ = record_demos(recipe.task, HELDOUT, seed=int(meta["seed"]), history=recipe.horizon.history,
                              predict=recipe.horizon.predict, execute=recipe.horizon.execute, progress=False,
                              first_episode=int(meta["next_episode"]))
    encoder = norms.key_encoder
    row = {"task": recipe.task, "modes": int(demos[keys.MODE].max()) + 1, "hand": hand}
    views = {"learned": lambda d: norms.key_feature.normalize(encoder(d[keys.ACTION_CHUNK])),
             "action": lambda d: d[keys.ACTION_CHUNK].flatten(1),
             "hand": lambda d: (d[keys.FINAL_STATE] if hand == "final_state" else
                                synthetic_key_feature(hand, d[keys.ACTION_CHUNK], d, recipe.task))}
    for name, view in views.items():
        row[f"purity_{name}"] = purity(view(demos), demos[keys.MODE], view(heldout), heldout[keys.MODE])

    source = recipe.experts[next(n for n, s in recipe.experts.items()
                                 if isinstance(s.get("data"), dict) and s["data"].get("source") == "recovery")]["data"]
    spec = {**source, "states": min(int(source["states"]), 100), "actions_per_state": min(int(source["actions_per_state"]), 40)}
    a_norm, x_norm, _, _, z_learned = candidate_actions(
        run.experts, spec, demos, feature="learned", action_normalizer=norms.action,
        observation_normalizer=norms.observation, sampler=recipe.plan.source_sampler(source),
        action_shape=recipe.action_shape, generator=torch.Generator().manual_seed(seed), task=recipe.task,
        encoder=encoder)
    S, A = z_learned.shape[:2]
    chunks = norms.action.unnormalize(a_norm)
    z_hand = feature_normalizer(hand, demos, norms.action, recipe.task).normalize(
        synthetic_key_feature(hand, chunks, demos, recipe.task)).reshape(S, A, -1)
    close = (squared_distances(x_norm) < float(source["delta_x"])) & ~torch.eye(A, dtype=torch.bool)
    far_learned = squared_distances(z_learned) > float(source["delta_z"])
    far_hand = squared_distances(z_hand) > hand_delta
    row["pairs"] = int(close.sum())
    row["agreement"] = float((far_learned == far_hand)[close].float().mean())
    row["far_learned"] = float(far_learned[close].float().mean())
    row["far_hand"] = float(far_hand[close].float().mean())
    d_learned = squared_distances(z_learned)
    row["sweep"] = [(scale * float(source["delta_z"]),
                     float((d_learned > scale * float(source["delta_z"]))[close & ~far_hand].float().mean()),
                     float((d_learned <= scale * float(source["delta_z"]))[close & far_hand].float().mean()))
                    for scale in SWEEP]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="ccdp_learned run folders")
    parser.add_argument("--demos", action="append", type=Path, required=True,
                        help="each run's demonstrations folder, in the order of the runs")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sweep", action="store_true",
                        help="also, per run, the learned feature's errors against the hand-given one's decision "
                             "at other δ_z: pairs the hand-given feature calls near that it calls far, and the "
                             "reverse")
    args = parser.parse_args()
    if len(args.demos) != len(args.runs):
        parser.error(f"give one --demos per run ({len(args.runs)} runs, {len(args.demos)} --demos)")
    torch.set_num_threads(args.threads)
    print("| task | modes | hand feature | purity learned | purity action | purity hand | pairs | agreement | "
          "far (learned) | far (hand) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = [study(run, demos) for run, demos in zip(args.runs, args.demos)]
    for r in rows:
        print(f"| {r['task']} | {r['modes']} | {r['hand']} | {r['purity_learned']:.3f} | {r['purity_action']:.3f} | "
              f"{r['purity_hand']:.3f} | {r['pairs']} | {r['agreement']:.3f} | {r['far_learned']:.3f} | "
              f"{r['far_hand']:.3f} |")
    if args.sweep:
        for r in rows:
            print(f"\n{r['task']}: δ_z | hand-near pairs called far | hand-far pairs called near")
            for delta, near_far, far_near in r["sweep"]:
                print(f"  {delta:.3g} | {near_far:.3f} | {far_near:.3f}")


if __name__ == "__main__":
    main()
