"""Training every expert of a recipe: ε-prediction MSE, AdamW, cosine LR, EMA weights.

:func:`train_run` works in stages:

1. **plan** (:mod:`ccdp.train.plan`): from the recipe (and, on ``--resume``, the run directory) which
   networks are fitted, in which order, on which data sources, and what is kept — decided, and printed,
   before anything is written;
2. **data** (:mod:`ccdp.train.data`): the normalized demonstration rows, and for each fitting with a
   ``recovery`` source its dataset synthesized from the experts trained so far (:mod:`ccdp.train.recovery`);
3. **fit** (:func:`fit_expert`, this module);
4. **save** through the run directory (:mod:`ccdp.runs`): normalizers, every expert's checkpoint, the
   recovery statistics and hole check, ``TRAINED`` last.

Seeds: every network's streams (initialization, batches, synthesis, hole check) are those of
:mod:`ccdp.config.seeds`, compiled once in the recipe's plan (:mod:`ccdp.config.plan`).

Resume: every checkpoint records what it was trained from (:func:`ccdp.train.plan.expert_record`).
``train_run(..., resume=True)`` keeps an expert whose record the recipe reproduces, retrains (and prints why)
one whose record differs — and every expert trained on data it synthesized or on top of it (``residual``) —
and continues an interrupted training from its in-progress checkpoint ``experts/NAME.PHASE.partial.pt``,
written atomically every ``save_every`` steps and on Ctrl-C.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.config.schema import Recipe
from ccdp.experts import Expert
from ccdp.experts.checkpoint import schedule_record
from ccdp.runs.checkpoints import load_expert_weights, save_expert
from ccdp.runs.directory import (
    drop_in_progress,
    mark_trained,
    partial_path,
    save_hole_check,
    save_recovery_stats,
    save_region_frequencies,
    stage_path,
    start_training,
)
from ccdp.runs.loading import build_networks
from ccdp.runs.normalizers import save_normalizers
from ccdp.train import distributed
from ccdp.train.data import TrainingData, record_heldout
from ccdp.train.fit import SAVE_EVERY, fit_expert
from ccdp.train.log import LOGS_DIR, LossLog, NullLog, make_logger
from ccdp.train.plan import FitStep, TrainingPlan, plan_training
from ccdp.util.files import CHECKPOINT_FORMAT, atomic_save
from ccdp.util.records import text_hash, versions


# ------------------------------------------------------------------ a whole run
def train_run(recipe: Recipe, run: str | Path, demos: TensorDict, *, resume: bool = False,
              progress: bool = True, save_every: int = SAVE_EVERY, demos_meta: dict | None = None,
              logger: str | None = "csv", device: torch.device | str | None = None,
              prepared: TrainingPlan | None = None, resumable: bool = True) -> dict[str, Expert]:
    """Train every expert of ``recipe`` on ``demos`` into the run directory ``run``; returns the experts.

    ``resumable``: on Ctrl-C, say that ``--resume`` continues the run (False when ``run`` is a temporary folder
    that is removed on an interrupt, as in a replacement of a whole run).

    Without ``resume`` the run's own files (not ``RUN/demos``) are removed first. With it, what is kept and
    what is retrained is decided (and printed) before anything is written.

    ``demos_meta`` (the dataset's ``meta.json``): where its ``demo`` scenario stream stopped, so that the
    episodes after it are recorded as held-out demonstrations for a validation loss (none without it).
    ``logger``: the TorchRL logger beside RUN/train_log.csv — ``csv`` (RUN/logs/), ``tensorboard``,
    ``wandb`` or ``none`` (:mod:`ccdp.train.log`). ``device``: where the networks are fitted (the
    returned experts, and the checkpoints, are on the CPU). Under ``torchrun`` every process trains
    (:mod:`ccdp.train.distributed`) and only rank 0 writes ``run``. ``prepared``: the training plan a caller
    already made for this run and these demos (:func:`~ccdp.train.plan.plan_training`), so it is not made twice."""
    run = Path(run)
    make_logger(logger, run / LOGS_DIR, check_only=True)  # an unavailable logger is refused before any work
    experts = build_networks(recipe)
    plan = prepared if prepared is not None else plan_training(recipe, run, demos, resume, experts)  # 1. plan
    plan.normalizers.attach_to(experts)
    compiled = recipe.plan
    distributed.barrier()  # every process has read the run before rank 0 writes it
    out = _RunWriter(run, recipe, plan, experts, logger, enabled=distributed.is_main())
    for note in plan.notes if out.enabled else ():
        print(f"resume: {note}", flush=True)
    out.start(resume)
    heldout = record_heldout(demos_meta)
    if heldout is None and demos_meta is not None and out.enabled:
        print("no validation loss: the demonstrations' meta.json does not say where their scenario stream "
              "stopped (recorded before ccdp kept next_episode); record them again for one", flush=True)
    torch.manual_seed(compiled.train_seed)
    schedule = compiled.schedule
    data = TrainingData(recipe, demos, plan.normalizers, schedule, progress=progress and out.enabled,  # 2. data
                        heldout=heldout)
    if recipe.selector:  # DP*: the demonstrated share of every region, for `mode: frequency`
        out.region_frequencies(data.demo_rows[keys.REGION])
    for name in plan.kept():
        load_expert_weights(run, name, experts[name], compiled)
    for name in plan.load_stage:
        load_expert_weights(run, name, experts[name], compiled, path=stage_path(run, name))
    try:
        for step in plan.steps:
            step_data = data.for_step(step, experts)
            out.recovery_stats(step, step_data.recovery_stats)
            fit_expert(experts[step.name], step_data.rows, step_data.present, compiled.networks[step.name].train,  # 3. fit
                       schedule, seed=step.seed, desc=step.name, log=out.log, progress=progress,
                       row_weights=step_data.row_weights, action_normalizer=plan.normalizers.action,
                       resume_from=plan.partials.get((step.name, step.phase)),
                       save_state=out.partial_saver(step), save_every=save_every, phase=step.phase,
                       validation=data.validation_for(step, experts), device=device)
            out.finished(step)  # 4. save
            if step.synthesizes and out.enabled:
                check = data.hole_check(step.name, experts, step_data.recovery_rows,
                                        seed=compiled.networks[step.name].seeds.check)
                save_hole_check(run, step.name, check)
    except KeyboardInterrupt:
        if out.enabled and resumable:
            print(f"interrupted: the finished experts and an in-progress checkpoint are in {run / 'experts'}; "
                  "continue with --resume", flush=True)
        raise
    finally:
        out.log.close()
    out.trained()
    distributed.barrier()  # the run is complete when any process returns
    return experts


class _RunWriter:
    """What a training writes into the run, through :mod:`ccdp.runs` — on rank 0 only (``enabled``): the other
    processes of a DDP training write nothing. Every checkpoint carries the network's record, the noise
    schedule, the versions and the recipe's hash."""

    def __init__(self, run: Path, recipe: Recipe, plan: TrainingPlan, experts: dict[str, Expert],
                 logger: str | None, *, enabled: bool):
        self.run, self.recipe, self.plan, self.experts, self.logger = run, recipe, plan, experts, logger
        self.enabled = enabled
        self.specs = recipe.networks()
        self.schedule = schedule_record(recipe.diffusion, recipe.plan.schedule.betas)
        self.recipe_hash = text_hash(recipe.to_yaml())
        self.log = NullLog()

    def start(self, resume: bool) -> None:
        if not self.enabled:
            return
        start_training(self.run, self.recipe, resume=resume)
        for name in self.plan.kept():  # a finished expert needs no in-progress state
            drop_in_progress(self.run, name)
        save_normalizers(self.run, self.plan.normalizers, self.plan.demos_crc)
        self.log = LossLog(self.run / "train_log.csv", make_logger(self.logger, self.run / LOGS_DIR))

    def region_frequencies(self, regions: torch.Tensor) -> None:
        if self.enabled:
            save_region_frequencies(self.run, regions)

    def recovery_stats(self, step: FitStep, stats: list[dict]) -> None:
        if not (self.enabled and step.synthesizes):
            return
        save_recovery_stats(self.run, step.name, stats)
        for i, record in enumerate(stats):
            self.log.scalars(f"{step.name}/recovery_data{i}", record)

    def partial_saver(self, step: FitStep) -> Callable[[dict], None] | None:
        if not self.enabled:
            return None
        path = partial_path(self.run, step.name, step.phase)

        def save_state(state: dict) -> None:
            atomic_save({"format": CHECKPOINT_FORMAT, "name": step.name, "record": self.plan.records[step.name],
                         "train_state": state, "diffusion": self.schedule, "versions": versions(),
                         "recipe_hash": self.recipe_hash}, path)
        return save_state

    def finished(self, step: FitStep) -> None:
        """The network after ``step``: its checkpoint (or first stage); its in-progress state is dropped."""
        if not self.enabled:
            return
        name = step.name
        save_expert(self.run, name, self.experts[name], self.specs[name], record=self.plan.records[name],
                    schedule=self.schedule, recipe_hash=self.recipe_hash,
                    path=None if step.final else stage_path(self.run, name))
        if step.final:
            drop_in_progress(self.run, name)
        else:
            partial_path(self.run, name, step.phase).unlink(missing_ok=True)

    def trained(self) -> None:
        if self.enabled:
            mark_trained(self.run)
