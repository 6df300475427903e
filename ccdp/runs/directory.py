"""A run directory: its layout, its checkpoints (saved atomically, loaded with ``weights_only=True``), what a
training writes into it and how a finished run is loaded.

Layout::

    RUN/recipe.yaml          the resolved recipe (RUN/source.txt: the file it came from)
    RUN/demos/               the demonstrations (when the run recorded them)
    RUN/normalizers.pt       action / observation / key-feature normalizers (+ the demos' fingerprint)
    RUN/experts/NAME.pt      one checkpoint per trained network (EMA weights; see ccdp.experts.checkpoint)
    RUN/experts/NAME.PHASE.partial.pt   an interrupted training of NAME (PHASE: demos | recovery)
    RUN/experts/NAME.demos.pt           a multi-source network after its demonstrations phase
    RUN/recovery/NAME.json   recovery-dataset statistics and the hole check
    RUN/regions.json         DP*: the demonstrated share of every region
    RUN/train_log.csv        expert, phase, step, loss, lr, grad_norm, val_loss, val_loss_t0..4 (ccdp.train.log)
    RUN/logs/                the TorchRL logger's files (``--logger csv``: logs/train/scalars/EXPERT/PHASE/*.csv)
    RUN/TRAINED              written last: the run is complete
    RUN/results.json         written by ``ccdp run``

Every expert checkpoint records what its weights follow from; resuming keeps an expert only when the recipe
reproduces that record (:mod:`ccdp.train.plan`).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch

from ccdp.config.schema import Recipe
from ccdp.errors import CheckpointError
from ccdp.util.files import write_json

#: what a run directory holds besides its demonstrations (a fresh training starts without any of them)
RUN_FILES = ("recipe.yaml", "source.txt", "normalizers.pt", "experts", "recovery", "train_log.csv", "logs", "TRAINED",
             "regions.json", "train_curves.png", "results.json")
#: what nothing outside the run writes over (``ccdp eval --out RUN/results.json`` is fine)
RUN_OWN = tuple(f for f in RUN_FILES if f != "results.json") + ("demos",)


def visible_entries(path: Path) -> list[str]:
    """A folder's entries less the hidden ones (ccdp's temporaries and locks start with a dot)."""
    return sorted(p.name for p in Path(path).iterdir() if not p.name.startswith("."))


def contents(path: Path) -> str:
    """What ``path`` is, in a few words: ``a file``, ``an empty folder``, ``a folder holding a, b, c, …``."""
    path = Path(path)
    if not path.is_dir():
        return "a file"
    names = sorted(p.name for p in path.iterdir())
    if not names:
        return "an empty folder"
    return f"a folder holding {', '.join(names[:3])}{', …' if len(names) > 3 else ''} ({len(names)} entries)"


#: files a command may write into a run beside its own (``ccdp eval RUN --out RUN/val.json``, a video)
EXTRA_SUFFIXES = (".json", ".mp4", ".png")


def is_run(path: Path) -> bool:
    """Whether ``path`` is a run folder ccdp wrote: a ``recipe.yaml``, a run's files and nothing else but
    results files, videos and pictures."""
    path = Path(path)
    if not (path.is_dir() and (path / "recipe.yaml").is_file()):
        return False
    own = set(RUN_FILES) | {"demos"}
    return all(name in own or (path / name).is_file() and Path(name).suffix in EXTRA_SUFFIXES
               for name in visible_entries(path))


# ------------------------------------------------------------------ checkpoints of a run
def expert_path(run: Path, name: str) -> Path:
    return run / "experts" / f"{name}.pt"


def partial_path(run: Path, name: str, phase: str) -> Path:
    """The in-progress checkpoint of one training phase (``demos`` or ``recovery``) of a network."""
    return run / "experts" / f"{name}.{phase}.partial.pt"


def stage_path(run: Path, name: str) -> Path:
    """A multi-source network after its first phase (the demonstrations): the data of its second phase are
    synthesized from it, so a resumed second phase needs it."""
    return run / "experts" / f"{name}.demos.pt"


def save_region_frequencies(run: Path, regions: torch.Tensor) -> None:
    """``RUN/regions.json``: the share of the demonstration rows in each region (one-hot ``regions`` [M, R])."""
    counts = regions.sum(0)
    write_json({"counts": counts.long().tolist(), "frequencies": (counts / counts.sum()).tolist()},
               run / "regions.json")


# ------------------------------------------------------------------ writing a training into the run
def start_training(run: Path, recipe: Recipe, *, resume: bool) -> None:
    """Open ``run`` for a training: not finished any more, and without the results and curves of its older
    weights; without ``resume`` its own files are removed (not RUN/demos), with it the files of networks the
    recipe does not train (the run holds one method's files only); the resolved recipe and where it came from
    are saved."""
    run.mkdir(parents=True, exist_ok=True)
    for stale in ("TRAINED", "results.json", "train_curves.png"):
        (run / stale).unlink(missing_ok=True)
    if not resume:
        clear_run(run)
    else:
        drop_other_networks(run, set(recipe.networks()))
    own_recipe = recipe.source is not None and Path(recipe.source).resolve() == (run / "recipe.yaml").resolve()
    recipe.save(run / "recipe.yaml")
    if recipe.source is not None and not (own_recipe and (run / "source.txt").exists()):
        (run / "source.txt").write_text(str(recipe.source) + "\n")  # where the recipe came from, for the results


#: what a run's own demonstrations follow from (besides the method, a resume may change none of it)
DEMO_KEYS = ("task", "task_args", "seed", "demos", "horizon")


def check_resume(run: Path, recipe: Recipe, *, own_demos: bool) -> None:
    """Refuse (:class:`CheckpointError` naming the key) a resume that would make the run misstate what it holds:
    another method (other networks than the run's: a run folder holds one method's files), or, when the run
    trains on its own ``RUN/demos``, other demonstrations than those it recorded (its ``recipe.yaml`` would
    claim them)."""
    import yaml

    from ccdp.util.records import first_difference

    path = run / "recipe.yaml"
    if not path.is_file():
        return
    try:
        stored = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return  # an unreadable recipe.yaml: the training plan refuses it, naming the file
    if not isinstance(stored, dict):
        return
    asked = yaml.safe_load(recipe.to_yaml())
    networks = sorted(recipe.networks())
    experts = stored.get("experts")
    had = sorted(n for n, spec in experts.items() if not (isinstance(spec, dict) and "from" in spec)) \
        if isinstance(experts, dict) else None
    if had is not None and had != networks:
        raise CheckpointError(f"--resume {run}: experts: {', '.join(had)} -> {', '.join(networks)} changes the "
                              "run's method (a run folder holds one method's files); --overwrite to redo it, or "
                              "choose another --out")
    if not (own_demos and (run / "demos").exists()):
        return
    for key in DEMO_KEYS:
        diff = first_difference({key: stored.get(key)}, {key: asked.get(key)})
        if diff is not None:
            raise CheckpointError(f"--resume {run}: {diff} changes the demonstrations the run recorded in "
                                  "RUN/demos; resume with the run's values, or --overwrite to redo it (or choose "
                                  "another --out)")


def drop_in_progress(run: Path, name: str) -> None:
    """Remove a network's in-progress checkpoints and first stage: it is finished."""
    for stale in (partial_path(run, name, "demos"), partial_path(run, name, "recovery"), stage_path(run, name)):
        stale.unlink(missing_ok=True)


def recovery_path(run: Path, name: str) -> Path:
    return run / "recovery" / f"{name}.json"


def save_recovery_stats(run: Path, name: str, stats: list[dict]) -> None:
    """``RUN/recovery/NAME.json``: the statistics of every recovery source synthesized for ``name``."""
    write_json({"sources": stats}, recovery_path(run, name))


def save_hole_check(run: Path, name: str, check: dict) -> None:
    """Add the hole check (how much the trained recovery expert avoids its failure) to RUN/recovery/NAME.json."""
    path = recovery_path(run, name)
    record = json.loads(path.read_text()) if path.exists() else {}
    record["check"] = check
    write_json(record, path)


def drop_other_networks(run: Path, names: set[str]) -> None:
    """Remove the checkpoints and recovery statistics of every network not in ``names``."""
    for folder, suffix in (("experts", ".pt"), ("recovery", ".json")):
        if not (run / folder).is_dir():
            continue
        for path in (run / folder).iterdir():
            if path.name.endswith(suffix) and path.name.split(".")[0] not in names:
                path.unlink()


def mark_trained(run: Path) -> None:
    (run / "TRAINED").write_text("ok\n")


def clear_run(run: Path) -> None:
    """Remove a run's own files (not its demonstrations): a fresh training leaves nothing of an older one."""
    for entry in RUN_FILES:
        path = run / entry
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def replace_whole(out: str | Path, build: Callable[[Path], object]):
    """Build a directory in a fresh sibling ``.NAME.new-*`` and rename it over ``out``: nothing of the old
    ``out`` survives, and if ``build`` fails the old ``out`` is untouched. Returns what ``build`` returned."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent))
    try:
        result = build(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.replace(out, old / "run")
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return result
