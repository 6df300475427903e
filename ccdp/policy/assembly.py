"""A trained run assembled into a :class:`~ccdp.policy.policy.CCDPPolicy`: the composed graph, the sampler, the
failure memory, DP*'s region selector and the candidate selector."""

from __future__ import annotations

import copy
import json

import torch

from ccdp.composers import compose
from ccdp.config.schema import Recipe
from ccdp.errors import CheckpointError
from ccdp.policy.candidates import COHERENCE_DECAY, GRAPH_EXPERT, CandidateSelector, DenoisingRank
from ccdp.policy.memory import FailureMemory
from ccdp.policy.policy import CCDPPolicy
from ccdp.policy.regions import RegionSelector, num_regions
from ccdp.runs.loading import TrainedRun
from ccdp.tasks import task_info
from ccdp.tasks.key_features import key_feature_dim, synthetic_key_feature


def failure_feature_dim(recipe: Recipe) -> int:
    info = task_info(recipe.task)
    if recipe.failures["feature"] == "region":
        return num_regions(recipe.selector, info.num_modes)
    return key_feature_dim(info, recipe.horizon.predict, recipe.failures)


def build_policy(run: TrainedRun, seed: int = 0) -> CCDPPolicy:
    recipe = run.recipe
    plan = recipe.plan
    info, schedule = plan.task, plan.schedule
    eps = compose(recipe.graph, run.experts, num_train_steps=schedule.num_steps)
    selector = None
    if recipe.selector:
        selector = RegionSelector(num_regions(recipe.selector, info.num_modes), mode=recipe.selector["mode"],
                                  frequencies=_region_frequencies(run))
    low, high = info.action_bounds
    memory = FailureMemory(recipe.failures["feature"], failure_feature_dim(recipe), recipe.failures["max_failures"],
                           records=info.cls.memory_records)
    candidates = _candidate_selector(run, schedule, eps)
    sampler = copy.deepcopy(plan.sampler)  # the policy's own: moving it to a device leaves the plan's alone
    return CCDPPolicy(eps, sampler, run.normalizers.action,
                      predict=recipe.horizon.predict, execute=recipe.horizon.execute,
                      action_low=low, action_high=high, selector=selector, seed=seed, memory=memory,
                      candidates=candidates, key_encoder=run.normalizers.key_encoder)


def _candidate_selector(run: TrainedRun, schedule, graph) -> CandidateSelector | None:
    """The recipe's ``candidates`` section as a selector (ccdp/candidates.py), or None."""
    spec, recipe = run.recipe.candidates, run.recipe
    if spec is None:
        return None
    feature, task = recipe.failures["feature"], recipe.task
    encoder = run.normalizers.key_encoder
    feature_of = (lambda chunks: synthetic_key_feature(feature, chunks, None, task, encoder)) if spec["reject"] else None
    rank = None
    if spec["keep"] == "likely":
        expert = graph if spec["expert"] == GRAPH_EXPERT else run.experts[spec["expert"]]
        rank = DenoisingRank(expert, schedule.alphas_cumprod, spec["noise_levels"])
    delta_z = spec.get("delta_z", recipe.failures["delta_z"])
    return CandidateSelector(spec["count"], delta_z, feature_of, run.normalizers.key_feature,
                             keep=spec["keep"], rank=rank, when=spec["when"],
                             decay=spec.get("decay", COHERENCE_DECAY))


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
