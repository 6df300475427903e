"""Composers: expert graphs compiled to one TensorDictModule writing the composed ε."""

from ccdp.composers.compose import FOREACH_SETS, ComposedEps, compose
from ccdp.composers.graph import Composition, ExpertNode, Node, Term, format_formula, parse_graph
from ccdp.composers.weights import (
    AdaptiveWeight,
    ConstantWeight,
    FailureWeight,
    ScheduledWeight,
    Weight,
    parse_weight,
    register_adaptive_weight,
    register_weight_schedule,
    registered_adaptive_weights,
    registered_weight_schedules,
)

__all__ = [
    "FOREACH_SETS",
    "AdaptiveWeight",
    "ComposedEps",
    "Composition",
    "ConstantWeight",
    "ExpertNode",
    "FailureWeight",
    "Node",
    "ScheduledWeight",
    "Term",
    "Weight",
    "compose",
    "format_formula",
    "parse_graph",
    "parse_weight",
    "register_adaptive_weight",
    "register_weight_schedule",
    "registered_adaptive_weights",
    "registered_weight_schedules",
]
