"""Recipes: YAML (read with omegaconf) -> a validated :class:`Recipe`.

A recipe names a task, the horizon (H, L, p of the paper), the experts (the
denoisers ε_a, ε_s, ε_h, ε_z, or views of one shared network), the graph that
composes them (DESIGN.md §5) and the diffusion, sampler, training and
evaluation settings. :func:`load_recipe` reads it, merges the ``quick``
section (``--quick``) and then the ``--set`` dotlist overrides, resolves
interpolations, imports the recipe's ``plugins`` (the only import a recipe can
trigger) and validates everything, so that a bad recipe fails at once with one
:class:`~ccdp.errors.RecipeError` naming the file and the key path, e.g.
``recipes/x.yaml: graph.terms[1].weight: weight must be a finite number, got 'abc'``.

Seeds: the top-level ``seed`` chooses the demonstrations and the evaluation scenarios (``ccdp demos
--recipe``, ``ccdp run``, ``ccdp eval``); ``train.seed`` (default: ``seed``) seeds every expert's
initialization (each expert under its own seed derived from it and the expert's name,
:func:`ccdp.training.expert_seed`), its data order and the recovery-data synthesis — so two training
seeds on the same demonstrations and scenarios differ in their networks only.

Keys mean what they say: ``train.steps`` replaces ``train.epochs``, so giving both (in one ``train``
mapping, after ``--quick`` and ``--set``) is an error naming ``train.epochs``.

Units: ``delta_z`` and ``delta_x`` of a recovery data source are thresholds on
*squared* Euclidean distances, ‖z(a) − z(a^f)‖² > δ_z and ‖x − x^f‖² < δ_x,
measured in the experts' normalized space (paper §IV-C, DESIGN.md §1).
"""

from __future__ import annotations

from ccdp.config.load import load_recipe
from ccdp.config.schema import (SECTIONS, TOP_LEVEL_KEYS, Horizon, Recipe, TaskDims, check_section,  # noqa: F401
                                data_sources)

__all__ = ["Horizon", "Recipe", "load_recipe", "SECTIONS", "TOP_LEVEL_KEYS", "data_sources"]
