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
    RUN/train_log.csv        expert, phase, step, loss, lr, grad_norm, val_loss, val_loss_t0..4 (ccdp.training_log)
    RUN/logs/                the TorchRL logger's files (``--logger csv``: logs/train/scalars/EXPERT/PHASE/*.csv)
    RUN/TRAINED              written last: the run is complete
    RUN/results.json         written by ``ccdp run``

Every expert checkpoint records what its weights follow from; resuming keeps an expert only when the recipe
reproduces that record (:mod:`ccdp.training_plan`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
import zlib
from collections.abc import Callable
from pathlib import Path

import torch
import yaml
from tensordict import TensorDict

from ccdp import keys
from ccdp.diffusion import build_schedule
from ccdp.errors import CheckpointError
from ccdp.experts import Expert, ExpertView, Normalizer, build_expert
from ccdp.experts.checkpoint import (CHECKPOINT_FORMAT, atomic_save, check_schedule, plain,
                                     safe_load, tensor_crc, versions, write_json)
from ccdp.recipe import Recipe, load_recipe
from ccdp.recovery import feature_normalizer, synthetic_key_feature
from ccdp.composers import compose
from ccdp.diffusion import build_sampler
from ccdp.failures import FailureMemory
from ccdp.policy import CCDPPolicy
from ccdp.regions import RegionSelector, num_regions
from ccdp.candidates import GRAPH_EXPERT, CandidateSelector, DenoisingRank
from ccdp.tasks import task_info

#: what a run directory holds besides its demonstrations (a fresh training starts without any of them)
RUN_FILES = ("recipe.yaml", "source.txt", "normalizers.pt", "experts", "recovery", "train_log.csv", "logs", "TRAINED",
             "regions.json", "train_curves.png", "results.json")
#: what nothing outside the run writes over (``ccdp eval --out RUN/results.json`` is fine)
RUN_OWN = tuple(f for f in RUN_FILES if f != "results.json") + ("demos",)


# ------------------------------------------------------------------ the recipe
def expert_seed(seed: int, name: str) -> int:
    """A per-expert seed that does not depend on the order experts are trained in."""
    return (int(seed) * 1_000_003 + zlib.crc32(name.encode())) % (2**31)


def train_seed_of(recipe: Recipe) -> int:
    """``train.seed``, defaulting to the recipe's ``seed``."""
    seed = recipe.train.get("seed")
    return recipe.seed if seed is None else int(seed)


def typed_experts(recipe: Recipe) -> dict[str, dict]:
    """The experts that own a network (views ``{from: net}`` excluded)."""
    return {n: s for n, s in recipe.experts.items() if "from" not in s}


class Normalizers(torch.nn.Module):
    """The run-wide normalizers (the units every expert and δ_z agree on)."""

    def __init__(self, action: Normalizer, observation: Normalizer, key_feature: Normalizer):
        super().__init__()
        self.action, self.observation, self.key_feature = action, observation, key_feature

    @classmethod
    def fit(cls, demos: TensorDict, feature: str, action_bounds, task: str | None = None) -> "Normalizers":
        """Actions are normalized by the env's action bounds (a physical range, so that x0 clipping at ±1
        keeps samples inside the workspace); observations and key features by the demonstrations' range."""
        low, high = (torch.as_tensor(b, dtype=torch.float32) for b in action_bounds)
        action = Normalizer(low.shape[-1]).fit(torch.stack([low, high]))
        return cls(action, Normalizer(demos[keys.OBSERVATION].shape[-1]).fit(demos[keys.OBSERVATION]),
                   feature_normalizer(feature, demos, action, task))

    @classmethod
    def empty(cls, action_dim: int, obs_dim: int, feature_dim: int) -> "Normalizers":
        return cls(Normalizer(action_dim), Normalizer(obs_dim), Normalizer(feature_dim))


def demos_fingerprint(demos: TensorDict) -> int:
    """crc32 of the demonstrations' actions and conditions: a resumed run trains on the same data."""
    return tensor_crc(*(demos[k] for k in (keys.ACTION_CHUNK, keys.OBSERVATION, keys.HISTORY) if k in demos.keys()))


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


def save_expert(run: Path, name: str, expert: Expert, spec: dict, *, record: dict | None = None,
                schedule: dict | None = None, recipe_hash: str | None = None, path: Path | None = None) -> None:
    atomic_save({"format": CHECKPOINT_FORMAT, "name": name, "spec": plain(spec), "record": record,
                 "diffusion": schedule, "versions": versions(), "recipe_hash": recipe_hash,
                 "state_dict": expert.state_dict(), "train_state": _without_ema(getattr(expert, "train_state", None))},
                path or expert_path(run, name))


def _without_ema(state: dict | None) -> dict | None:
    """A finished training's state, less its EMA weights: they are the checkpoint's ``state_dict``."""
    return None if state is None else {k: v for k, v in state.items() if k != "ema"}


def _run_diffusion(run: Path) -> dict | None:
    """The ``diffusion`` section of RUN/recipe.yaml (read without validating it), if any."""
    try:
        cfg = yaml.safe_load((run / "recipe.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return None
    return cfg.get("diffusion") if isinstance(cfg, dict) else None


def load_expert_weights(run: Path, name: str, expert: Expert, diffusion: dict | None = None,
                        path: Path | None = None) -> dict:
    """Load a checkpoint's (EMA) weights into ``expert``; returns the checkpoint.

    Refuses experts trained on another noise schedule than ``diffusion`` (default: RUN/recipe.yaml's)."""
    path = path or expert_path(run, name)
    state = safe_load(path)
    diffusion = _run_diffusion(run) if diffusion is None else diffusion
    if diffusion is not None and state.get("diffusion"):
        check_schedule(state["diffusion"], diffusion, build_schedule(diffusion).betas, str(path))
    try:
        expert.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{path}: does not match the recipe's expert '{name}' "
                              f"({str(err).splitlines()[0]})") from None
    expert.eval()
    return state


def save_normalizers(run: Path, normalizers: Normalizers, demos_crc: int | None = None) -> None:
    atomic_save({"format": CHECKPOINT_FORMAT, "state_dict": normalizers.state_dict(), "demos": demos_crc},
                run / "normalizers.pt")


def normalized_feature(recipe: Recipe) -> str:
    """The key feature whose normalizer a run stores: DP*'s region memory is measured in action space."""
    feature = recipe.failures["feature"]
    return feature if feature != "region" else "action"


def load_normalizers(run: Path, recipe: Recipe, state: dict | None = None) -> Normalizers:
    info = task_info(recipe.task)
    dims = info.key_feature_dims(recipe.horizon.predict)
    feature_dim = dims[normalized_feature(recipe)]
    normalizers = Normalizers.empty(info.action_dim, info.cls.obs_dim, feature_dim)
    state = safe_load(run / "normalizers.pt") if state is None else state
    try:
        normalizers.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{run / 'normalizers.pt'}: does not match the recipe ({err})") from None
    return normalizers


def save_region_frequencies(run: Path, regions: torch.Tensor) -> None:
    """``RUN/regions.json``: the share of the demonstration rows in each region (one-hot ``regions`` [M, R])."""
    counts = regions.sum(0)
    write_json({"counts": counts.long().tolist(), "frequencies": (counts / counts.sum()).tolist()},
               run / "regions.json")


# ------------------------------------------------------------------ writing a training into the run
def start_training(run: Path, recipe: Recipe, *, resume: bool) -> None:
    """Open ``run`` for a training: not finished any more; without ``resume`` its own files are removed (not
    RUN/demos); the resolved recipe and where it came from are saved."""
    run.mkdir(parents=True, exist_ok=True)
    (run / "TRAINED").unlink(missing_ok=True)
    if not resume:
        clear_run(run)
    own_recipe = recipe.source is not None and Path(recipe.source).resolve() == (run / "recipe.yaml").resolve()
    recipe.save(run / "recipe.yaml")
    if recipe.source is not None and not (own_recipe and (run / "source.txt").exists()):
        (run / "source.txt").write_text(str(recipe.source) + "\n")  # where the recipe came from, for the results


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


# ------------------------------------------------------------------ loading a finished run
def build_networks(recipe: Recipe, train_seed: int | None = None) -> dict[str, Expert]:
    """Every expert of the recipe, untrained: typed experts own networks, views share them.

    Each network is initialized under its own seed, ``expert_seed(train_seed, NAME + "/init")`` (default:
    the recipe's ``train.seed``), inside a forked RNG: the global RNG is left as it was."""
    seed = train_seed_of(recipe) if train_seed is None else int(train_seed)
    shapes = recipe.condition_shapes()
    experts: dict[str, Expert] = {}
    for name, spec in typed_experts(recipe).items():
        with torch.random.fork_rng(devices=[]):  # every shape the recipe provides, as recipe checking does
            torch.manual_seed(expert_seed(seed, name + "/init"))
            experts[name] = build_expert(spec, action_shape=recipe.action_shape, condition_shapes=shapes, name=name)
    for name, spec in recipe.experts.items():
        if "from" in spec:
            experts[name] = ExpertView(experts[spec["from"]], conditions=list(spec.get("conditions", [])), name=name)
        elif "residual" in spec:
            experts[name].core.set_residual_base(experts[spec["residual"]].core)  # mlp: zero_init starts Δ at 0
    return experts


@dataclasses.dataclass
class TrainedRun:
    """A run directory, loaded: the resolved recipe, its experts (weights loaded) and normalizers."""

    path: Path
    recipe: Recipe
    experts: dict[str, Expert]
    normalizers: Normalizers


def load_run(path: str | Path, device: str | torch.device | None = None) -> TrainedRun:
    """A finished run; its experts and normalizers on ``device`` (default: the CPU). Checkpoints are read onto the
    CPU (``map_location``) whatever device they were trained on, then moved."""
    path = Path(path)
    if not (path / "recipe.yaml").is_file():
        raise CheckpointError(f"{path}: not a ccdp run directory (no recipe.yaml); train one with `ccdp train`")
    recipe = load_recipe(path / "recipe.yaml")
    if not (path / "TRAINED").exists():
        raise CheckpointError(f"{path}: training did not finish; continue it with `ccdp train ... --resume`")
    experts = build_networks(recipe)
    for name in typed_experts(recipe):
        load_expert_weights(path, name, experts[name])
    normalizers = load_normalizers(path, recipe)
    if device is not None:
        for expert in experts.values():
            expert.to(device)
        normalizers.to(device)
    return TrainedRun(path, recipe, experts, normalizers)


def failure_feature_dim(recipe: Recipe) -> int:
    info = task_info(recipe.task)
    if recipe.failures["feature"] == "region":
        return num_regions(recipe.selector, info.num_modes)
    return info.key_feature_dims(recipe.horizon.predict)[recipe.failures["feature"]]


def build_policy(run: TrainedRun, seed: int = 0) -> CCDPPolicy:
    recipe = run.recipe
    info = task_info(recipe.task)
    schedule = build_schedule(recipe.diffusion)
    eps = compose(recipe.graph, run.experts, num_train_steps=schedule.num_steps)
    selector = None
    if recipe.selector:
        selector = RegionSelector(num_regions(recipe.selector, info.num_modes), mode=recipe.selector["mode"],
                                  frequencies=_region_frequencies(run))
    low, high = info.action_bounds
    memory = FailureMemory(recipe.failures["feature"], failure_feature_dim(recipe), recipe.failures["max_failures"],
                           records=info.cls.memory_records)
    candidates = _candidate_selector(run, schedule, eps)
    return CCDPPolicy(eps, build_sampler(recipe.sampler, schedule), run.normalizers.action,
                      predict=recipe.horizon.predict, execute=recipe.horizon.execute,
                      action_low=low, action_high=high, selector=selector, seed=seed, memory=memory,
                      candidates=candidates)


def _candidate_selector(run: TrainedRun, schedule, graph) -> CandidateSelector | None:
    """The recipe's ``candidates`` section as a selector (ccdp/candidates.py), or None."""
    spec, recipe = run.recipe.candidates, run.recipe
    if spec is None:
        return None
    feature, task = recipe.failures["feature"], recipe.task
    feature_of = (lambda chunks: synthetic_key_feature(feature, chunks, None, task)) if spec["reject"] else None
    rank = None
    if spec["keep"] == "likely":
        expert = graph if spec["expert"] == GRAPH_EXPERT else run.experts[spec["expert"]]
        rank = DenoisingRank(expert, schedule.alphas_cumprod, spec["noise_levels"])
    delta_z = spec.get("delta_z", recipe.failures["delta_z"])
    return CandidateSelector(spec["count"], delta_z, feature_of, run.normalizers.key_feature,
                             keep=spec["keep"], rank=rank, when=spec["when"])


def _region_frequencies(run: TrainedRun) -> torch.Tensor | None:
    """The demonstrated region shares written by training (``RUN/regions.json``); needed by ``mode: frequency``."""
    path = run.path / "regions.json"
    if not path.exists():
        if run.recipe.selector["mode"] == "frequency":
            raise CheckpointError(f"{path}: missing; selector.mode 'frequency' needs the region shares that "
                                  "training writes (retrain the run)")
        return None
    try:
        return torch.tensor(json.loads(path.read_text())["frequencies"])
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: unreadable region shares ({e}); retrain the run") from None
