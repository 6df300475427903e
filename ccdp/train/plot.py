"""``ccdp plot-train RUN``: the training curves of a run, drawn from ``RUN/train_log.csv`` into a PNG.

One row of panels per network: its training and validation loss per phase (``demos``, ``recovery``: a shared
network's two phases side by side, each from its own step 0), and its validation loss per noise-level bucket
of the last phase that has one. Needs matplotlib (the ``[viz]`` extra).
"""

from __future__ import annotations

from pathlib import Path

from ccdp.errors import CCDPError
from ccdp.train.log import read_log
from ccdp.util.files import atomic_write

#: the picture formats plot_training writes
FORMATS = (".png", ".pdf", ".svg")


def _series(rows: list[dict], key: str) -> tuple[list[int], list[float]]:
    points = [(r["step"], r[key]) for r in rows if r.get(key) is not None]
    return [s for s, _ in points], [v for _, v in points]


def plot_training(run: str | Path, out: str | Path | None = None) -> Path:
    """Draw RUN/train_log.csv into ``out`` (default RUN/train_curves.png); returns the path."""
    run = Path(run)
    path = run / "train_log.csv"
    if not path.is_file():
        raise CCDPError(f"{path}: no training log; train the run first (`ccdp train`)")
    try:
        rows = read_log(path)
    except (KeyError, ValueError) as err:
        raise CCDPError(f"{path}: unreadable training log ({type(err).__name__}: {err})") from None
    if not rows:
        raise CCDPError(f"{path}: the training log is empty")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise CCDPError("plot-train needs matplotlib: pip install 'ccdp[viz]'") from None
    experts = list(dict.fromkeys(r["expert"] for r in rows))
    phases = {e: list(dict.fromkeys(r["phase"] for r in rows if r["expert"] == e)) for e in experts}
    columns = max(len(p) for p in phases.values()) + 1
    fig, axes = plt.subplots(len(experts), columns, figsize=(4.2 * columns, 3.0 * len(experts)), squeeze=False)
    for i, expert in enumerate(experts):
        bucketed = None
        for j, phase in enumerate(phases[expert]):
            mine = [r for r in rows if r["expert"] == expert and r["phase"] == phase]
            ax = axes[i][j]
            ax.plot(*_series(mine, "loss"), label="train (batch)", lw=1, alpha=0.7)
            steps, val = _series(mine, "val_loss")
            if val:
                ax.plot(steps, val, "o-", label="val (held-out demos, EMA)", ms=3)
                bucketed = (phase, mine)
            ax.set_yscale("log")
            ax.set_title(f"{expert} / {phase}")
            ax.set_xlabel("step")
            ax.set_ylabel("ε-MSE")
            ax.legend(fontsize=7)
        ax = axes[i][columns - 1]
        if bucketed is not None:
            phase, mine = bucketed
            buckets = sorted(k for k in mine[0] if k.startswith("val_loss_t"))
            for k in buckets:
                ax.plot(*_series(mine, k), label=f"t bucket {k.removeprefix('val_loss_t')}", lw=1)
            ax.set_yscale("log")
            ax.set_title(f"{expert} / {phase}: val by noise level (0: least)")
            ax.set_xlabel("step")
            ax.legend(fontsize=7)
        else:
            ax.set_title(f"{expert}: no validation loss")
            ax.axis("off")
        for j in range(len(phases[expert]), columns - 1):
            axes[i][j].axis("off")
    fig.tight_layout()
    out = Path(out) if out is not None else run / "train_curves.png"
    if out.suffix.lower() not in FORMATS:
        raise CCDPError(f"{out}: must name a FILE.png, FILE.pdf or FILE.svg")
    try:
        atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=110, format=out.suffix.lower()[1:]))
    finally:
        plt.close(fig)
    return out
