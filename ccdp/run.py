"""A run directory: its layout, its checkpoints (saved atomically, loaded with ``weights_only=True``) and
what ``--resume`` keeps of it.

Layout::

    RUN/recipe.yaml          the resolved recipe (RUN/source.txt: the file it came from)
    RUN/demos/               the demonstrations (when the run recorded them)
    RUN/normalizers.pt       action / observation / key-feature normalizers (+ the demos' fingerprint)
    RUN/experts/NAME.pt      one checkpoint per trained network (EMA weights; see ccdp.experts.checkpoint)
    RUN/experts/NAME.PHASE.partial.pt   an interrupted training of NAME (PHASE: demos | recovery)
    RUN/experts/NAME.demos.pt           a multi-source network after its demonstrations phase
    RUN/recovery/NAME.json   recovery-dataset statistics and the hole check
    RUN/regions.json         DP*: the demonstrated share of every region
    RUN/train_log.csv        expert, step, loss, lr
    RUN/TRAINED              written last: the run is complete
    RUN/results.json         written by ``ccdp run``

Every expert checkpoint records what its weights follow from (:func:`expert_record`); resuming keeps an
expert only when the recipe reproduces that record (:func:`plan_training`).
"""

from __future__ import annotations

import copy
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
from ccdp.diffusion import build_schedule, without_corrector
from ccdp.errors import CheckpointError
from ccdp.experts import Expert, ExpertView, Normalizer, build_expert
from ccdp.experts.checkpoint import (CHECKPOINT_FORMAT, atomic_save, check_schedule, first_difference, plain,
                                     safe_load, tensor_crc, versions, write_json)
from ccdp.recipe import Recipe, data_sources, load_recipe
from ccdp.recovery import feature_normalizer
from ccdp.composers import compose
from ccdp.diffusion import build_sampler
from ccdp.failures import FailureMemory
from ccdp.policy import CCDPPolicy
from ccdp.regions import RegionSelector, num_regions
from ccdp.tasks import task_info

#: what a run directory holds besides its demonstrations (a fresh training starts without any of them)
RUN_FILES = ("recipe.yaml", "source.txt", "normalizers.pt", "experts", "recovery", "train_log.csv", "TRAINED",
             "regions.json", "results.json")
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


def expert_record(recipe: Recipe, name: str, normalizers: "Normalizers", demos_crc: int) -> dict:
    """What a network's weights follow from: --resume keeps a checkpoint only when this is unchanged."""
    spec = recipe.experts[name]
    record = {"task": recipe.task, "horizon": recipe.horizon.as_dict(), "spec": spec,
              "train": recipe.train_for(name), "seed": expert_seed(train_seed_of(recipe), name),
              "init_seed": expert_seed(train_seed_of(recipe), name + "/init"), "diffusion": recipe.diffusion,
              "normalizers": tensor_crc(*normalizers.state_dict().values()), "demos": demos_crc}
    if any(s["source"] == "recovery" for s in data_sources(spec)):
        synthesis = [s.get("sampler") for s in data_sources(spec) if s["source"] == "recovery"]
        record["synthesis"] = {"sampler": without_corrector(next(filter(None, synthesis), recipe.sampler)),
                               "failures": recipe.failures["feature"]}
    if "region" in spec.get("conditions", []):
        record["selector"] = recipe.selector
    return plain(record)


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


# ------------------------------------------------------------------ what --resume keeps
def _dependencies(recipe: Recipe, name: str) -> set[str]:
    """The other networks whose weights this network's training depends on (synthesis, residual base)."""
    spec = recipe.experts[name]
    deps = {recipe.network_of(s[role]) for s in data_sources(spec) if s["source"] == "recovery"
            for role in ("prior", "state") if s.get(role)}
    if "residual" in spec:
        deps.add(spec["residual"])
    deps.discard(name)
    return deps


def plan_training(recipe: Recipe, run: Path, demos: TensorDict, resume: bool,
                  experts: dict[str, Expert] | None = None) -> dict:
    """Everything ``train_run`` decides before its first write: the normalizers, which experts are kept (and
    why the others are retrained), which in-progress checkpoints continue. Raises on what it refuses.

    ``experts`` (untrained, from ``build_networks``): the kept checkpoints are tried on copies of them, so that
    weights that do not fit the network the recipe builds (a plugin's code changed) are retrained, not
    found out after the run was half rewritten."""
    run = Path(run)
    demos_crc = demos_fingerprint(demos)
    notes: list[str] = []
    normalizers = None
    if resume and (run / "recipe.yaml").is_file():
        try:
            stored = yaml.safe_load((run / "recipe.yaml").read_text()) or {}
        except yaml.YAMLError as err:
            raise CheckpointError(f"{run / 'recipe.yaml'}: unreadable ({type(err).__name__})") from None
        for key, asked in (("task", recipe.task), ("horizon", recipe.horizon.as_dict())):
            if stored.get(key) != asked:
                raise CheckpointError(f"{run / 'recipe.yaml'}: --resume: the run has {key} {stored.get(key)}, the "
                                      f"recipe asks for {asked}; train into another --out (or pass --overwrite)")
    if resume and (run / "normalizers.pt").exists():
        state = safe_load(run / "normalizers.pt")
        if state.get("demos") in (None, demos_crc):
            normalizers = load_normalizers(run, recipe, state)
        else:
            notes.append("the demonstrations changed: normalizers refitted, every expert retrained")
    if normalizers is None:
        normalizers = Normalizers.fit(demos, normalized_feature(recipe), task_info(recipe.task).action_bounds,
                                      task=recipe.task)
    records = {n: expert_record(recipe, n, normalizers, demos_crc) for n in typed_experts(recipe)}
    keep: dict[str, bool] = {}
    for name, record in records.items():
        path = expert_path(run, name)
        if not (resume and path.exists()):
            keep[name] = False
            continue
        ckpt = safe_load(path)  # a corrupt checkpoint is refused, not silently replaced
        stored = ckpt.get("record")
        if stored is None:  # before records: compare the spec alone
            stored, record = {"spec": ckpt.get("spec")}, {"spec": plain(recipe.experts[name])}
        diff = first_difference(stored, record)
        keep[name] = diff is None
        if diff is not None:
            notes.append(f"expert '{name}' changed ({diff}): retraining it")
    for name in [n for n, kept in keep.items() if kept and experts is not None]:
        try:
            load_expert_weights(run, name, copy.deepcopy(experts[name]), recipe.diffusion)  # a trial: no side effect
        except CheckpointError as err:
            keep[name] = False
            notes.append(f"expert '{name}' does not load into the recipe's network ({err}): retraining it")
    changed = True
    while changed:  # retrain what was trained on (or over) a retrained network
        changed = False
        for name in records:
            stale = [d for d in sorted(_dependencies(recipe, name)) if not keep.get(d, True)]
            if keep[name] and stale:
                keep[name], changed = False, True
                notes.append(f"expert '{name}' depends on retrained '{stale[0]}': retraining it")
    partials = {}
    for name, record in records.items():
        for phase in ("demos", "recovery"):
            path = partial_path(run, name, phase)
            if resume and not keep[name] and path.exists():
                ckpt = safe_load(path)
                if ckpt.get("record") == record and ckpt.get("train_state"):
                    partials[(name, phase)] = ckpt["train_state"]
                    notes.append(f"expert '{name}' ({phase}): continuing from step {ckpt['train_state']['step']}")
        if resume and not keep[name] and stage_path(run, name).exists():
            ckpt = safe_load(stage_path(run, name))
            if ckpt.get("record") == record:
                partials[(name, "stage")] = True
    return {"normalizers": normalizers, "records": records, "keep": keep, "partials": partials, "notes": notes,
            "demos": demos_crc}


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
        conds = {c: shapes[c] for c in spec.get("conditions", [])}
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(expert_seed(seed, name + "/init"))
            experts[name] = build_expert(spec, action_shape=recipe.action_shape, condition_shapes=conds, name=name)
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


def load_run(path: str | Path) -> TrainedRun:
    path = Path(path)
    if not (path / "recipe.yaml").is_file():
        raise CheckpointError(f"{path}: not a ccdp run directory (no recipe.yaml); train one with `ccdp train`")
    recipe = load_recipe(path / "recipe.yaml")
    if not (path / "TRAINED").exists():
        raise CheckpointError(f"{path}: training did not finish; continue it with `ccdp train ... --resume`")
    experts = build_networks(recipe)
    for name in typed_experts(recipe):
        load_expert_weights(path, name, experts[name])
    return TrainedRun(path, recipe, experts, load_normalizers(path, recipe))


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
    return CCDPPolicy(eps, build_sampler(recipe.sampler, schedule), run.normalizers.action,
                      predict=recipe.horizon.predict, execute=recipe.horizon.execute,
                      action_low=low, action_high=high, selector=selector, seed=seed, memory=memory)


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
