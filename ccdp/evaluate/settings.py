"""A trained run under other sampling-side settings, without retraining: ``ccdp eval RUN --set KEY=VALUE``.

The run's experts stay as trained; the overrides change only how they are composed and sampled and how the
episodes are run:

- ``graph`` and ``graph.*`` (the composition, its weights), ``candidates`` (``candidates=null`` removes it,
  ``candidates={count: 8, keep: likely, expert: graph}`` sets it) and ``candidates.*``, ``sampler`` and
  ``sampler.*`` (DDPM/DDIM, steps, η, clipping, a corrector);
- ``failures.delta_z`` and ``failures.max_failures`` (the memory; not where its size is a set expert's input),
  ``selector.mode`` (DP*'s region picks);
- ``eval.episodes``, ``eval.max_attempts``, ``eval.batch_size``.

Any other key is refused before anything is loaded: one the experts were trained under (``experts.*``,
``train.*``, ``demos.*``, ``diffusion.*``, ``horizon.*``, ``task``, ``seed``, ``failures.feature``, ...) with
"a training key; retrain with `ccdp train`". The recipe is then re-validated as a whole
(:func:`~ccdp.config.load.load_recipe` on the run's ``recipe.yaml`` plus the overrides), and refused if the
overrides changed anything the networks were trained under (a set-conditioned recovery expert's ``slots``
follow ``failures.max_failures``).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

from ccdp.errors import CCDPError, RecipeError

#: top-level key -> the keys below it an override may set (None: the whole section and anything below it)
SAMPLING_KEYS: dict[str, tuple[str, ...] | None] = {
    "graph": None,
    "candidates": None,
    "sampler": None,
    "eval": None,
    "failures": ("delta_z", "max_failures"),
    "selector": ("mode",),
}
#: keys that are not the sampling side's and not a training's either (a label, the --quick section, the tune space)
NOT_TRAINING = ("method", "quick", "tune")
ALLOWED = ("graph.*, candidates, sampler.*, failures.delta_z, failures.max_failures, selector.mode, eval.episodes, "
           "eval.max_attempts, eval.batch_size")


def override_key(item: str) -> list[str]:
    """The key path of one ``KEY=VALUE`` override as a list of names (list indices dropped):
    ``graph.terms[1].weight=2`` -> ``["graph", "terms", "weight"]``."""
    key, sep, _ = item.partition("=")
    parts = [p.split("[")[0].strip() for p in key.replace("[", ".[").split(".")]
    parts = [p for p in parts if p]
    if not sep or not parts:
        raise RecipeError("expected key.path=value", key=f"--set {item}")
    return parts


def check_sampling_override(item: str) -> None:
    """Refuse an override that is not sampling-side, naming its key (a :class:`CCDPError`)."""
    parts = override_key(item)
    key = ".".join(parts)
    top = parts[0]
    if top in SAMPLING_KEYS:
        allowed = SAMPLING_KEYS[top]
        if allowed is None or (len(parts) > 1 and parts[1] in allowed):
            return
    if top in NOT_TRAINING:
        raise CCDPError(f"--set {key}: not a sampling-side key (ccdp eval --set takes {ALLOWED})")
    raise CCDPError(f"--set {key}: a training key (the run's experts were trained under it); retrain with "
                    f"`ccdp train` (ccdp eval --set takes {ALLOWED})")


def check_sampling_overrides(overrides: Sequence[str]) -> None:
    for item in overrides:
        check_sampling_override(item)


def _trained_part(cfg: dict) -> dict:
    """A resolved recipe without what :data:`SAMPLING_KEYS` lets an override change."""
    out = copy.deepcopy(cfg)
    for top, below in SAMPLING_KEYS.items():
        if below is None:
            out.pop(top, None)
        elif isinstance(out.get(top), dict):
            for key in below:
                out[top].pop(key, None)
    return out


def sampling_recipe(run, overrides: Sequence[str]):
    """The run's recipe (its ``recipe.yaml``) with sampling-side ``overrides`` applied and validated again."""
    from ccdp.config.load import load_recipe
    from ccdp.util.records import first_difference

    overrides = list(overrides)
    check_sampling_overrides(overrides)
    recipe = load_recipe(run.path / "recipe.yaml", overrides=overrides)
    changed = first_difference(_trained_part(run.recipe.cfg), _trained_part(recipe.cfg))
    if changed is not None:
        raise CCDPError(f"--set {' '.join(overrides)}: changes what the experts were trained under ({changed}); "
                        "retrain with `ccdp train`")
    return recipe


def with_sampling_overrides(run, overrides: Sequence[str]):
    """The trained run ``run`` (a :class:`~ccdp.runs.loading.TrainedRun`) with its recipe under sampling-side
    ``overrides``: the same experts and normalizers, a new recipe (the run itself is left as it was)."""
    if not overrides:
        return run
    return dataclasses.replace(run, recipe=sampling_recipe(run, overrides))
