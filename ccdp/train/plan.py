"""What a training does, decided from the recipe (and, on ``--resume``, the run directory) before it writes.

A :class:`TrainingPlan` lists the work in order — one :class:`FitStep` per fitting of a network, with the
data sources it learns from — and what a resumed run keeps: the normalizers, the experts whose stored record
the recipe reproduces, and the in-progress checkpoints that continue. Order of the steps:

1. every network that learns from the demonstrations (alone, or first: a shared network trained on
   ``[demos, recovery]`` is trained on the demos, and that stage is checkpointed);
2. every network with a ``recovery`` source, after the networks its data are synthesized from, on all its
   sources (a shared network: fine-tuned from its first stage).

Seeds: the scheme of :mod:`ccdp.config.seeds`, compiled per network in the recipe's plan.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import yaml
from tensordict import TensorDict

from ccdp.errors import CheckpointError
from ccdp.experts import Expert
from ccdp.util.records import first_difference, plain, tensor_crc
from ccdp.util.files import safe_load
from ccdp.config.schema import Recipe
from ccdp.runs.normalizers import Normalizers, demos_fingerprint, fit_run_normalizers, load_normalizers
from ccdp.runs.directory import expert_path, partial_path, stage_path
from ccdp.config.plan import DEMOS, RECOVERY, Plan
from ccdp.config.schema import FAILURE, FAILURE_SET_CONDITION
from ccdp.runs.checkpoints import load_expert_weights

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


def expert_record(plan: Plan, name: str, normalizers: Normalizers, demos_crc: int) -> dict:
    """What a network's weights follow from: --resume keeps a checkpoint only when this is unchanged. The
    recipe's share is compiled (:attr:`ccdp.config.plan.NetworkPlan.record`); training adds the data's."""
    return plain({**plan.networks[name].record, "normalizers": tensor_crc(*_read_normalizers(plan, name, normalizers)),
                  "demos": demos_crc})


def _read_normalizers(plan: Plan, name: str, normalizers: Normalizers) -> list:
    """The normalizer tensors a network's training reads: the key feature's only where failures are among its
    conditions or its data (a policy trained on the demonstrations alone is the same network whatever key
    feature the run's failure memory uses, so two methods that differ only there share it)."""
    net = plan.networks[name]
    reads_feature = not net.single_phase or any(c in (FAILURE, FAILURE_SET_CONDITION) for c in net.spec.get("conditions", ()))
    state = normalizers.state_dict()
    return [v for k, v in state.items() if reads_feature or not k.startswith(("key_feature.", "key_encoder."))]


def fit_steps(plan: Plan, keep: dict[str, bool], partials: dict) -> tuple[list[FitStep], list[str]]:
    """The fittings in order (module docstring), and the networks whose first stage is loaded instead."""
    first, second, load_stage = [], [], []
    for name, net in plan.networks.items():
        if keep[name]:
            continue
        if any(s["source"] == DEMOS for s in net.sources):
            if not net.single_phase and partials.get((name, "stage")):
                load_stage.append(name)
            else:
                first.append(FitStep(name, DEMOS, ({"source": DEMOS},), net.seeds.demos, final=net.single_phase))
        if not net.single_phase:
            second.append(FitStep(name, RECOVERY, net.sources, net.seeds.recovery, final=True))
    return first + second, load_stage


def training_records(plan: Plan, demos: TensorDict) -> dict[str, dict]:
    """Every network's training record on ``demos`` for a fresh training (reads and writes nothing)."""
    normalizers = fit_normalizers(plan, demos)
    crc = demos_fingerprint(demos)
    return {n: expert_record(plan, n, normalizers, crc) for n in plan.networks}


def fit_normalizers(plan: Plan, demos: TensorDict) -> Normalizers:
    return fit_run_normalizers(plan.recipe, demos, plan.task.action_bounds)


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
            load_expert_weights(run, name, copy.deepcopy(experts[name]), recipe.plan)  # a trial: no side effect
        except CheckpointError as err:
            keep[name] = False
            notes.append(f"expert '{name}' does not load into the recipe's network ({err}): retraining it")
    changed = True
    while changed:  # retrain what was trained on (or over) a retrained network
        changed = False
        for name in records:
            stale = [d for d in sorted(recipe.plan.networks[name].dependencies) if not keep.get(d, True)]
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
    plan = recipe.plan
    if normalizers is None:
        normalizers = fit_normalizers(plan, demos)
    records = {n: expert_record(plan, n, normalizers, demos_crc) for n in plan.networks}
    keep = _kept_experts(recipe, run, records, resume, experts, notes)
    partials = _continued(run, records, keep, resume, notes)
    steps, load_stage = fit_steps(plan, keep, partials)
    return TrainingPlan(normalizers, records, keep, partials, notes, demos_crc, steps, load_stage)
