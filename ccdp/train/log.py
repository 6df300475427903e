"""Training logs: the table ``RUN/train_log.csv`` and a TorchRL logger (``torchrl.record.loggers``).

Every ``LOG_EVERY`` optimizer steps (and at the last) a fitting writes one row:

========================  ===================================================================
``expert``, ``phase``     the network and its training phase (``demos`` | ``recovery``): a shared
                          network's two phases are two series, their steps each start at 0
``step``                  the optimizer step within the phase
``loss``                  ε-MSE of that step's training batch (the live weights; a velocity expert's: its v-MSE)
``lr``, ``grad_norm``     learning rate; gradient norm before clipping at 1
``val_loss``              ε-MSE of the EMA weights (the ones saved) on the held-out demonstrations,
                          every ``VAL_EVERY`` steps and at the last; empty where there are none
``val_loss_tK``           the same on noise level bucket K of ``NOISE_BUCKETS`` equal ranges of
                          the diffusion timestep t (t0: the least noise)
========================  ===================================================================

The same scalars go to a TorchRL logger as ``EXPERT/PHASE/NAME``: ``csv`` (default,
``CSVLogger`` under ``RUN/logs/``), ``tensorboard`` or ``wandb`` when that package is installed, or none.
The recovery synthesis statistics (``RUN/recovery/NAME.json``) go to it as ``EXPERT/recovery_data/NAME``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ccdp.errors import CCDPError

LOGGERS = ("csv", "tensorboard", "wandb", "none")
LOG_EVERY = 25  # optimizer steps between two rows
VAL_EVERY = 100  # optimizer steps between two validation losses
NOISE_BUCKETS = 5
LOGS_DIR = "logs"  # RUN/logs/: the TorchRL logger's files
EXPERIMENT = "train"
_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}


def bucket_columns(buckets: int = NOISE_BUCKETS) -> list[str]:
    return [f"val_loss_t{k}" for k in range(buckets)]


COLUMNS = ["expert", "phase", "step", "loss", "lr", "grad_norm", "val_loss", *bucket_columns()]


def make_logger(kind: str | None, log_dir: Path, *, check_only: bool = False):
    """A TorchRL logger of ``kind`` writing under ``log_dir``; None for ``none``. A kind whose package is not
    installed is refused with what to install (``check_only``: refuse, create nothing)."""
    kind = kind or "csv"
    if kind not in LOGGERS:
        raise CCDPError(f"--logger: must be one of {', '.join(LOGGERS)}, got {kind!r}")
    if kind == "none" or check_only and kind == "csv":
        return None
    package = _PACKAGES.get(kind)
    if package is not None:
        import importlib.util

        if importlib.util.find_spec(package) is None:
            raise CCDPError(f"--logger {kind}: the '{package}' package is not installed (pip install {package})")
    if check_only:
        return None
    from torchrl.record.loggers import get_logger

    log_dir.mkdir(parents=True, exist_ok=True)
    kwargs = {"wandb_kwargs": {"project": "ccdp"}} if kind == "wandb" else {}
    return get_logger(kind, logger_name=str(log_dir), experiment_name=EXPERIMENT, **kwargs)


class LossLog:
    """Rows of ``RUN/train_log.csv`` (module docstring), also sent to a TorchRL logger (``backend``).

    A fitting calls :meth:`begin` with its network and phase, then for every row :meth:`attach` with the
    row's extra metrics (gradient norm, validation losses) and :meth:`write` with its training loss."""

    def __init__(self, path: Path, backend=None):
        self.path, self.backend = Path(path), backend
        fresh = not self.path.exists() or _header(self.path) != COLUMNS
        self.file = self.path.open("w" if fresh else "a", newline="")
        self.writer = csv.writer(self.file)
        if fresh:
            self.writer.writerow(COLUMNS)
        self.phase = "demos"
        self.extra: dict[str, float] = {}

    def begin(self, expert: str, phase: str, start: int = 0) -> None:
        """A fitting of ``expert``'s ``phase`` starts at optimizer step ``start``: rows the log already holds for it
        from that step on (written after the checkpoint it resumes from, or by a training it replaces) are
        dropped, so the log holds every (expert, phase, step) once."""
        self.phase, self.extra = phase, {}
        self._drop_rows(expert, phase, start)

    def _drop_rows(self, expert: str, phase: str, start: int) -> None:
        self.file.flush()
        with self.path.open(newline="") as f:
            rows = list(csv.reader(f))
        stale = [r for r in rows[1:] if len(r) > 2 and r[0] == expert and r[1] == phase and int(r[2]) >= start]
        if not stale:
            return
        kept = [rows[0]] + [r for r in rows[1:] if not (len(r) > 2 and r[0] == expert and r[1] == phase
                                                         and int(r[2]) >= start)]
        self.file.close()
        from ccdp.util.files import atomic_write

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as out:
                csv.writer(out).writerows(kept)
        atomic_write(self.path, write)
        self.file = self.path.open("a", newline="")
        self.writer = csv.writer(self.file)

    def attach(self, **metrics: float | None) -> None:
        """Metrics of the row the next :meth:`write` makes (None: not measured at that step)."""
        self.extra = {k: v for k, v in metrics.items() if v is not None}

    def write(self, expert: str, step: int, loss: float, lr: float) -> None:
        metrics = {"loss": loss, "lr": lr, **self.extra}
        self.extra = {}
        self.writer.writerow([expert, self.phase, step] + [_cell(metrics.get(c)) for c in COLUMNS[3:]])
        self.file.flush()
        if self.backend is not None:
            for key, value in metrics.items():
                self.backend.log_scalar(f"{expert}/{self.phase}/{key}", float(value), step=step)

    def scalars(self, prefix: str, values: dict) -> None:
        """Numbers of a record (e.g. the recovery synthesis statistics) to the TorchRL logger, as ``PREFIX/KEY``."""
        if self.backend is None:
            return
        for key, value in values.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                self.backend.log_scalar(f"{prefix}/{key}", float(value), step=0)

    def close(self) -> None:
        self.file.close()


class NullLog(LossLog):
    """The log of a process that writes nothing (a DDP training's ranks other than 0)."""

    def __init__(self):
        self.phase, self.extra = "demos", {}

    def begin(self, expert: str, phase: str, start: int = 0) -> None:
        self.phase, self.extra = phase, {}

    def write(self, expert: str, step: int, loss: float, lr: float) -> None:
        self.extra = {}

    def scalars(self, prefix: str, values: dict) -> None:
        pass

    def close(self) -> None:
        pass


def _header(path: Path) -> list[str] | None:
    with path.open(newline="") as f:
        return next(csv.reader(f), None)


def _cell(value: float | None) -> str:
    return "" if value is None else f"{value:.6g}"


def read_log(path: Path) -> list[dict]:
    """The rows of a ``train_log.csv``: numbers as floats (None where empty); an older log without a
    ``phase`` column reads as phase ``demos``."""
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for row in rows:
        record = {"expert": row["expert"], "phase": row.get("phase") or "demos", "step": int(row["step"])}
        for key, value in row.items():
            if key not in ("expert", "phase", "step") and key is not None:
                record[key] = float(value) if value not in (None, "") else None
        out.append(record)
    return out
