"""How a learned key feature's code lies over the action space, for trained ``feature: learned`` runs.

On the run's demonstrations' chunks a (normalized by the action bounds, flat) and their codes c = E(a)
(normalized as δ_z measures them):

- **affine fit**: the least-squares fit c ≈ A a + b and the share of the codes' variance it explains (R²). Near 1,
  the code is the chunk turned and scaled, and nothing more; the matrix A is printed when it is small;
- **local stretch**: ‖E(a + r u) − E(a)‖ / r for random unit directions u at radius ``--radius`` (normalized
  action units), its 5 / 50 / 95 % quantiles. Equal quantiles mean that one δ_z is one radius everywhere.

    python benchmarks/studies/learned_code_geometry.py RUN [RUN ...] --demos DEMOS_DIR [--radius 0.25]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from ccdp import keys
from ccdp.demos.dataset import load_demos
from ccdp.runs.loading import load_run
from ccdp.tasks.key_features import chunk_normalizer


def geometry(run_dir: Path, demos_dir: Path, radius: float, seed: int = 0) -> dict:
    run = load_run(run_dir)
    encoder, codes = run.normalizers.key_encoder, run.normalizers.key_feature
    if encoder is None:
        raise SystemExit(f"{run_dir}: not a feature: learned run (no key encoder)")
    demos, _ = load_demos(demos_dir, task=run.recipe.task)
    chunks = demos[keys.ACTION_CHUNK].float()
    flat_norm = chunk_normalizer(run.normalizers.action, chunks.shape[1])
    a = flat_norm.normalize(chunks.flatten(1))
    with torch.no_grad():
        c = codes.normalize(encoder(chunks))
        X = torch.cat([a, torch.ones(a.shape[0], 1)], 1).double()
        solution = torch.linalg.lstsq(X, c.double()).solution
        residual = c.double() - X @ solution
        r2 = 1 - float(residual.square().sum() / (c.double() - c.double().mean(0)).square().sum())
        g = torch.Generator().manual_seed(seed)
        u = torch.randn(a.shape, generator=g)
        u = u / u.norm(dim=1, keepdim=True)
        moved = flat_norm.unnormalize(a + radius * u).reshape(chunks.shape)
        stretch = (codes.normalize(encoder(moved)) - c).norm(dim=1) / radius
    q = torch.quantile(stretch.double(), torch.tensor([0.05, 0.5, 0.95], dtype=torch.float64))
    return {"run": str(run_dir), "r2": r2, "A": solution[:-1].T.tolist(), "stretch": q.tolist(),
            "chunk_dim": a.shape[1], "code_dim": c.shape[1]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="feature: learned run folders")
    parser.add_argument("--demos", type=Path, required=True, help="the runs' demonstrations")
    parser.add_argument("--radius", type=float, default=0.25, help="normalized action units (default 0.25)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print("| run | chunk → code | affine R² | stretch 5 / 50 / 95 % | A |\n|---|---|---|---|---|")
    for run in args.runs:
        g = geometry(run, args.demos, args.radius)
        A = (" ".join(f"{v:+.2f}" for row in g["A"] for v in row)) if g["chunk_dim"] * g["code_dim"] <= 8 else "—"
        print(f"| {g['run']} | {g['chunk_dim']} → {g['code_dim']} | {g['r2']:.4f} | "
              f"{' / '.join(f'{v:.2f}' for v in g['stretch'])} | {A} |")


if __name__ == "__main__":
    main()
