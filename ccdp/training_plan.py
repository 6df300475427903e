"""What a training does, decided from the recipe (and, on ``--resume``, the run directory) before it writes.

A :class:`TrainingPlan` lists the work in order — one :class:`FitStep` per fitting of a network, with the
data sources it learns from — and what a resumed run keeps: the normalizers, the experts whose stored record
the recipe reproduces, and the in-progress checkpoints that continue. Order of the steps:

1. every network that learns from the demonstrations (alone, or first: a shared network trained on
   ``[demos, recovery]`` is trained on the demos, and that stage is checkpointed);
2. every network with a ``recovery`` source, after the networks its data are synthesized from, on all its
   sources (a shared network: fine-tuned from its first stage).

Seeds: each fitting draws its batches from ``expert_seed(train.seed, NAME)`` (``NAME/recovery`` for the
second phase), each recovery source is synthesized under ``NAME/recoveryI`` and checked under ``NAME/check``.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import yaml
from tensordict import TensorDict

from ccdp.diffusion import without_corrector
from ccdp.errors import CheckpointError
from ccdp.experts import Expert
from ccdp.experts.checkpoint import first_difference, plain, safe_load, tensor_crc
from ccdp.recipe import Recipe, data_sources
from ccdp.run import (Normalizers, demos_fingerprint, expert_path, expert_seed, load_expert_weights,
                      load_normalizers, normalized_feature, partial_path, stage_path, train_seed_of, typed_experts)
from ccdp.tasks import task_info

DEMOS, RECOVERY = "demos", "recovery"  # the two training phases of a network (and its two kinds of data source)
PHASES = (DEMOS, RECOVERY)


@dataclasses.dataclass(frozen=True)
class FitStep:
    """One fitting of one network: ``phase`` names it (and its in-progress checkpoint)."""

    name: str
    phase: str
    sources: tuple[dict, ...]  # the data sources of this fitting (``{"source": "demos"}`` or a recovery source)
    seed: int  # the batches' seed
    final: bool  # True: this fitting finishes the network; False: its first stage (RUN/experts/NAME.demos.pt)

    @property
    def synthesizes(self) -> bool:
        return any(s["source"] == RECOVERY for s in self.sources)


@dataclasses.dataclass
class TrainingPlan:
    """Everything ``train_run`` decides before its first write."""

    normalizers: Normalizers
    records: dict[str, dict]  # network -> what its weights follow from (:func:`expert_record`)
    keep: dict[str, bool]  # network -> its finished checkpoint is kept
    partials: dict[tuple[str, str], dict | bool]  # (network, phase) -> train_state to continue; (network, "stage")
    notes: list[str]  # why what is retrained is retrained
    demos_crc: int
    steps: list[FitStep]  # the fittings, in order (kept networks and loaded first stages excluded)
    load_stage: list[str]  # multi-source networks whose first stage is loaded, not refitted

    def kept(self) -> list[str]:
        return [n for n, k in self.keep.items() if k]


def expert_record(recipe: Recipe, name: str, normalizers: Normalizers, demos_crc: int) -> dict:
    """What a network's weights follow from: --resume keeps a checkpoint only when this is unchanged."""
    spec = recipe.experts[name]
    record = {"task": recipe.task, "horizon": recipe.horizon.as_dict(), "spec": spec,
              "train": recipe.train_for(name), "seed": expert_seed(train_seed_of(recipe), name),
              "init_seed": expert_seed(train_seed_of(recipe), name + "/init"), "diffusion": recipe.diffusion,
              "normalizers": tensor_crc(*normalizers.state_dict().values()), "demos": demos_crc}
    if any(s["source"] == RECOVERY for s in data_sources(spec)):
        synthesis = [s.get("sampler") for s in data_sources(spec) if s["source"] == RECOVERY]
        record["synthesis"] = {"sampler": without_corrector(next(filter(None, synthesis), recipe.sampler)),
                               "failures": recipe.failures["feature"]}
    if "region" in spec.get("conditions", []):
        record["selector"] = recipe.selector
    return plain(record)


def fit_steps(recipe: Recipe, keep: dict[str, bool], partials: dict) -> tuple[list[FitStep], list[str]]:
    """The fittings in order (module docstring), and the networks whose first stage is loaded instead."""
    seed = train_seed_of(recipe)
    first, second, load_stage = [], [], []
    for name, spec in typed_experts(recipe).items():
        if keep[name]:
            continue
        sources = tuple(data_sources(spec))
        single = all(s["source"] == DEMOS for s in sources)
        if any(s["source"] == DEMOS for s in sources):
            if not single and partials.get((name, "stage")):
                load_stage.append(name)
            else:
                first.append(FitStep(name, DEMOS, ({"source": DEMOS},), expert_seed(seed, name), final=single))
        if not single:
            second.append(FitStep(name, RECOVERY, sources, expert_seed(seed, name + "/recovery"), final=True))
    return first + second, load_stage


def _dependencies(recipe: Recipe, name: str) -> set[str]:
    """The other networks whose weights this network's training depends on (synthesis, residual base)."""
    spec = recipe.experts[name]
    deps = {recipe.network_of(s[role]) for s in data_sources(spec) if s["source"] == RECOVERY
            for role in ("prior", "state") if s.get(role)}
    if "residual" in spec:
        deps.add(spec["residual"])
    deps.discard(name)
    return deps


def _check_same_run(recipe: Recipe, run: Path) -> None:
    """--resume into a run of another task or horizon is refused (its demonstrations cannot match)."""
    try:
        stored = yaml.safe_load((run / "recipe.yaml").read_text()) or {}
    except yaml.YAMLError as err:
        raise CheckpointError(f"{run / 'recipe.yaml'}: unreadable ({type(err).__name__})") from None
    for key, asked in (("task", recipe.task), ("horizon", recipe.horizon.as_dict())):
        if stored.get(key) != asked:
            raise CheckpointError(f"{run / 'recipe.yaml'}: --resume: the run has {key} {stored.get(key)}, the "
                                  f"recipe asks for {asked}; train into another --out (or pass --overwrite)")


def _kept_experts(recipe: Recipe, run: Path, records: dict, resume: bool, experts: dict[str, Expert] | None,
                  notes: list[str]) -> dict[str, bool]:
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
    return keep


def _continued(run: Path, records: dict, keep: dict[str, bool], resume: bool, notes: list[str]) -> dict:
    partials: dict = {}
    if not resume:
        return partials
    for name, record in records.items():
        if keep[name]:
            continue
        for phase in PHASES:
            path = partial_path(run, name, phase)
            if path.exists():
                ckpt = safe_load(path)
                if ckpt.get("record") == record and ckpt.get("train_state"):
                    partials[(name, phase)] = ckpt["train_state"]
                    notes.append(f"expert '{name}' ({phase}): continuing from step {ckpt['train_state']['step']}")
        if stage_path(run, name).exists() and safe_load(stage_path(run, name)).get("record") == record:
            partials[(name, "stage")] = True
    return partials


def plan_training(recipe: Recipe, run: Path, demos: TensorDict, resume: bool,
                  experts: dict[str, Expert] | None = None) -> TrainingPlan:
    """The plan of a training into ``run`` on ``demos``: the normalizers, which experts are kept (and why the
    others are retrained), which in-progress checkpoints continue, the fittings in order. Raises on what it
    refuses; reads ``run``, writes nothing.

    ``experts`` (untrained, from ``build_networks``): the kept checkpoints are tried on copies of them, so that
    weights that do not fit the network the recipe builds (a plugin's code changed) are retrained, not
    found out after the run was half rewritten."""
    run = Path(run)
    demos_crc = demos_fingerprint(demos)
    notes: list[str] = []
    normalizers = None
    if resume and (run / "recipe.yaml").is_file():
        _check_same_run(recipe, run)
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
    keep = _kept_experts(recipe, run, records, resume, experts, notes)
    partials = _continued(run, records, keep, resume, notes)
    steps, load_stage = fit_steps(recipe, keep, partials)
    return TrainingPlan(normalizers, records, keep, partials, notes, demos_crc, steps, load_stage)
