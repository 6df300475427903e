"""The data of each fitting: rows from the demonstrations, recovery rows synthesized from trained experts
(:mod:`ccdp.train.recovery`), merged into one table whose absent conditions are marked null.

A row is the normalized action chunk ``action`` [L, d_a] and every condition it carries (observation,
history, DP*'s region label, a recovery pair's failure feature).
"""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.demos.dataset import record_demos
from ccdp.diffusion import NoiseSchedule
from ccdp.experts import Expert
from ccdp.config.schema import Recipe, data_sources
from ccdp.train.recovery import hole_ratio, synthesize
from ccdp.policy.regions import region_labels
from ccdp.runs.normalizers import Normalizers
from ccdp.tasks import task_info
from ccdp.train.plan import DEMOS, RECOVERY, FitStep

HELDOUT_FRACTION = 0.1  # held-out demonstrations per training demonstration (validation loss)


def demo_rows(recipe: Recipe, demos: TensorDict, normalizers: Normalizers) -> TensorDict:
    """Training rows from the demonstrations: normalized action + every condition they carry."""
    rows = TensorDict({"action": normalizers.action.normalize(demos[keys.ACTION_CHUNK]),
                       keys.OBSERVATION: demos[keys.OBSERVATION]}, batch_size=demos.batch_size)
    if recipe.horizon.history:
        rows[keys.HISTORY] = demos[keys.HISTORY]
    if recipe.selector:
        info = task_info(recipe.task)
        low, high = info.action_bounds
        rows[keys.REGION] = region_labels(demos, recipe.selector, info.num_modes, low, high)
    return rows


def merge_rows(sources: list[TensorDict], conditions: list[str],
               widths: dict[str, int] | None = None) -> tuple[TensorDict, dict[str, torch.Tensor]]:
    """Concatenate data sources; a condition a source lacks is zero-filled and marked absent (null).

    ``widths`` gives the flat size of conditions that no source carries (e.g. a shared network's ``failure``
    while it first learns from the demonstrations alone).
    """
    given = dict(widths or {})
    widths = {c: next((r[keys.CONDITION_KEYS[c]].shape[-1] for r in sources
                       if keys.CONDITION_KEYS[c] in r.keys(include_nested=True)),
                      given.get(c)) for c in conditions}
    merged, present = [], {c: [] for c in conditions}
    for rows in sources:
        n = rows.batch_size[0]
        out = TensorDict({"action": rows["action"]}, batch_size=[n])
        for c in conditions:
            key = keys.CONDITION_KEYS[c]
            carried = key in rows.keys(include_nested=True)  # nested: a set expert's ("failures", ...)
            out[key] = rows[key] if carried else torch.zeros(n, widths[c])
            present[c].append(torch.full((n,), carried, dtype=torch.bool))
        merged.append(out)
    return torch.cat(merged), {c: torch.cat(p) for c, p in present.items()}


def source_weights(tables: list[TensorDict]) -> torch.Tensor:
    """Row weights giving every data source the same share of each batch (300 demonstrations are not
    drowned by 50 000 recovery pairs)."""
    return torch.cat([torch.full((t.batch_size[0],), 1.0 / t.batch_size[0]) for t in tables])


@dataclasses.dataclass
class StepData:
    """What one fitting learns from."""

    rows: TensorDict
    present: dict[str, torch.Tensor]  # condition -> [M] bool: the row carries it (else: null)
    row_weights: torch.Tensor | None  # equal shares per source when there are several
    recovery_rows: TensorDict | None = None  # the last synthesized source (for the hole check)
    recovery_stats: list[dict] = dataclasses.field(default_factory=list)  # one record per synthesized source


class TrainingData:
    """The demonstration rows of a run, and every fitting's table (recovery sources synthesized on demand).

    ``heldout``: demonstrations that no network trains on (:func:`record_heldout`); every fitting whose
    network can be evaluated on them gets them as its validation rows."""

    def __init__(self, recipe: Recipe, demos: TensorDict, normalizers: Normalizers, schedule: NoiseSchedule,
                 *, progress: bool = True, heldout: TensorDict | None = None):
        self.recipe, self.demos, self.normalizers, self.schedule = recipe, demos, normalizers, schedule
        self.progress = progress
        self.demo_rows = demo_rows(recipe, demos, normalizers)
        self.heldout_rows = None if heldout is None else demo_rows(recipe, heldout, normalizers)

    def validation_for(self, step: FitStep, experts: dict[str, Expert]) -> StepData | None:
        """The held-out demonstration rows in ``step``'s network's conditions (a condition they lack is null),
        or None: no held-out demonstrations, or a network that cannot take the null of a condition they lack
        (a recovery expert conditioned on a failure alone)."""
        if self.heldout_rows is None:
            return None
        expert = experts[step.name]
        rows, present = merge_rows([self.heldout_rows], list(expert.conditions), expert.condition_dims)
        if not expert.nullable and not all(p.all() for p in present.values()):
            return None
        return StepData(rows, present, None)

    def for_step(self, step: FitStep, experts: dict[str, Expert]) -> StepData:
        """The table of ``step``: its sources in order; recovery ones synthesized from ``experts`` as trained."""
        tables, stats, recovery_rows = [], [], None
        for i, source in enumerate(step.sources):
            if source["source"] == DEMOS:
                tables.append(self.demo_rows)
                continue
            rows, record = self.synthesize(experts, source, seed=self.recipe.plan.networks[step.name].seeds.synthesis(i))
            tables.append(rows)
            stats.append(record)
            recovery_rows = rows
        expert = experts[step.name]
        rows, present = merge_rows(tables, list(expert.conditions), expert.condition_dims)
        weights = source_weights(tables) if len(tables) > 1 else None
        return StepData(rows, present, weights, recovery_rows, stats)

    def synthesize(self, experts: dict[str, Expert], source: dict, *, seed: int):
        recipe = self.recipe
        sampler = recipe.plan.source_sampler(source)
        if self.progress:
            print(f"synthesizing recovery data ({source['states']} states x {source['actions_per_state']} actions)")
        return synthesize(experts, source, self.demos, feature=recipe.failures["feature"],
                          action_normalizer=self.normalizers.action,
                          observation_normalizer=self.normalizers.observation, sampler=sampler,
                          action_shape=recipe.action_shape, generator=torch.Generator().manual_seed(seed),
                          task=recipe.task, encoder=self.normalizers.key_encoder)

    def hole_check(self, name: str, experts: dict[str, Expert], rows: TensorDict, *, seed: int,
                   samples: int = 256) -> dict:
        """How much the trained recovery expert avoids its conditioning failure (1 = no hole learned)."""
        recipe = self.recipe
        source = next(s for s in data_sources(recipe.experts[name]) if s["source"] == RECOVERY)
        g = torch.Generator().manual_seed(seed)
        pick = torch.randint(rows.batch_size[0], (min(samples, rows.batch_size[0]),), generator=g)
        sampler = recipe.plan.synthesis_sampler
        sets = keys.FAILURE_CONDITION not in rows.keys()  # a set-conditioned expert's rows
        failures = rows[keys.FAILURE_FEATURES if sets else keys.FAILURE_CONDITION][pick]
        return hole_ratio(experts[name], experts[source["prior"]], failures,
                          mask=rows[keys.FAILURE_MASK][pick] if sets else None,
                          feature=recipe.failures["feature"], demos=self.demos, delta_z=float(source["delta_z"]),
                          action_normalizer=self.normalizers.action, sampler=sampler,
                          action_shape=recipe.action_shape, generator=g, observations=rows[keys.OBSERVATION][pick],
                          task=recipe.task, encoder=self.normalizers.key_encoder)


def heldout_episodes(episodes: int) -> int:
    """How many held-out demonstrations a training of ``episodes`` demonstrations records for its validation
    loss: a tenth, at least 2 and at most 50."""
    return min(50, max(2, round(HELDOUT_FRACTION * episodes)))


def record_heldout(meta: dict, *, progress: bool = False) -> TensorDict | None:
    """Held-out demonstrations for the validation loss: the episodes of the ``demo`` scenario stream that follow
    those of the dataset ``meta`` describes (so the training set is unchanged). None where ``meta`` does not
    say where its stream stopped (a dataset recorded before ``next_episode``)."""
    if meta is None or meta.get("next_episode") is None:
        return None
    h = meta["horizon"]
    data, _ = record_demos(meta["task"], heldout_episodes(int(meta["episodes"])), int(meta["seed"]),
                           history=h["history"], predict=h["predict"], execute=h["execute"],
                           first_episode=int(meta["next_episode"]), progress=progress)
    return data
