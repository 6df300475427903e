"""A recipe compiled once: :func:`compile_recipe` resolves everything the stages need into a frozen :class:`Plan`.

The stages (demos, training, loading a run, the policy, evaluation, the reproduction) read the plan and never the
raw recipe: the noise schedule and the samplers are built here, every seed is derived here (through
:mod:`ccdp.config.seeds`), and each network's data sources, dependencies and its share of the training record
are resolved here. Training adds only what depends on the data: the normalizers, the data's checksum, and what
``--resume`` keeps (:mod:`ccdp.train.plan`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

from ccdp.config.schema import Recipe, data_sources
from ccdp.config.seeds import NetworkSeeds, train_seed_of
from ccdp.diffusion import NoiseSchedule, Sampler, build_sampler, build_schedule, without_corrector
from ccdp.tasks import task_info
from ccdp.tasks.registry import TaskInfo
from ccdp.util.records import plain

DEMOS, RECOVERY = "demos", "recovery"  # the two kinds of data source (and the two training phases of a network)


def steps_of(train: Mapping, rows: int) -> int:
    """Optimizer steps of one fitting on ``rows`` rows: ``train.steps``, else ``epochs`` passes of full batches."""
    batch = min(int(train["batch_size"]), int(rows))
    return int(train.get("steps") or 0) or max(1, int(train["epochs"]) * math.ceil(int(rows) / max(batch, 1)))


@dataclasses.dataclass(frozen=True)
class NetworkPlan:
    """One network of the recipe (an expert with a ``type``; views evaluate one of these)."""

    name: str
    spec: Mapping  # the resolved expert entry
    train: Mapping  # the resolved training settings (the recipe's ``train`` with the expert's own over it)
    seeds: NetworkSeeds
    sources: tuple[Mapping, ...]  # its data sources, in order
    dependencies: frozenset[str]  # networks its training depends on (recovery synthesis, residual base)
    record: Mapping  # the recipe's share of its training record (the data's share is added by training)

    @property
    def single_phase(self) -> bool:
        """Trained on the demonstrations alone (no recovery source)."""
        return all(s["source"] == DEMOS for s in self.sources)

    @property
    def synthesizes(self) -> bool:
        return any(s["source"] == RECOVERY for s in self.sources)

    def steps(self, rows: int) -> int:
        return steps_of(self.train, rows)


@dataclasses.dataclass(frozen=True)
class DemoRequest:
    """The demonstrations a recipe asks for (``ccdp.demos.dataset.record_requested`` records them)."""

    task: str
    episodes: int
    seed: int
    history: int
    predict: int
    execute: int


@dataclasses.dataclass(frozen=True)
class EvalPlan:
    """How a trained run is evaluated."""

    episodes: int
    batch_size: int | None
    max_attempts: int
    max_steps: int  # policy steps of one episode: max_attempts × the task's chunks per attempt


@dataclasses.dataclass(frozen=True)
class Plan:
    """Everything a recipe resolves to before any data exists (module docstring)."""

    recipe: Recipe
    task: TaskInfo
    action_shape: tuple[int, int]
    train_seed: int
    schedule: NoiseSchedule
    sampler: Sampler  # the recipe's sampler, corrector included (evaluation)
    synthesis_sampler: Sampler  # the same without its corrector (the default of a recovery source)
    networks: Mapping[str, NetworkPlan]
    demos: DemoRequest
    evaluation: EvalPlan

    def source_sampler(self, source: Mapping) -> Sampler:
        """The sampler that synthesizes a recovery source: its own ``sampler`` or the recipe's, without corrector."""
        own = source.get("sampler")
        return self.synthesis_sampler if not own else build_sampler(without_corrector(own), self.schedule)


def compile_recipe(recipe: Recipe) -> Plan:
    """Resolve ``recipe`` (already validated) into a :class:`Plan`."""
    info = task_info(recipe.task)
    train_seed = train_seed_of(recipe.train, recipe.seed)
    schedule = recipe.schedule if recipe.schedule is not None else build_schedule(recipe.diffusion)
    networks = {name: _network(recipe, name, train_seed) for name in recipe.networks()}
    h = recipe.horizon
    demos = DemoRequest(recipe.task, int(recipe.demos["episodes"]), recipe.seed, h.history, h.predict, h.execute)
    ev = recipe.eval
    evaluation = EvalPlan(int(ev["episodes"]), ev.get("batch_size"), int(ev["max_attempts"]),
                          int(ev["max_attempts"]) * int(getattr(info.cls, "chunks_per_attempt", 1)))
    return Plan(recipe, info, recipe.action_shape, train_seed, schedule, build_sampler(recipe.sampler, schedule),
                build_sampler(without_corrector(recipe.sampler), schedule), networks, demos,
                evaluation)


def _network(recipe: Recipe, name: str, train_seed: int) -> NetworkPlan:
    spec = recipe.experts[name]
    sources = tuple(data_sources(spec))
    seeds = NetworkSeeds(name, train_seed)
    deps = {recipe.network_of(s[role]) for s in sources if s["source"] == RECOVERY
            for role in ("prior", "state") if s.get(role)}
    if "residual" in spec:
        deps.add(spec["residual"])
    deps.discard(name)
    record = {"task": recipe.task, "horizon": recipe.horizon.as_dict(), "spec": spec,
              "train": recipe.train_for(name), "seed": seeds.demos, "init_seed": seeds.init,
              "diffusion": recipe.diffusion}
    if any(s["source"] == RECOVERY for s in sources):
        synthesis = [s.get("sampler") for s in sources if s["source"] == RECOVERY]
        record["synthesis"] = {"sampler": without_corrector(next(filter(None, synthesis), recipe.sampler)),
                               "failures": recipe.failures["feature"]}
    if "region" in spec.get("conditions", []):
        record["selector"] = recipe.selector
    return NetworkPlan(name, spec, recipe.train_for(name), seeds, sources, frozenset(deps), plain(record))
