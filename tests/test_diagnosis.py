"""benchmarks/studies/diagnosis.py: the sub-graphs it samples and its seeding (the probe itself needs a trained run)."""

import importlib.util
from pathlib import Path

import torch

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "studies" / "diagnosis.py"
_spec = importlib.util.spec_from_file_location("diagnosis", _PATH)
diagnosis = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(diagnosis)


def test_sub_graphs_split_the_recipe_graph():
    graph = {"base": "prior", "terms": [
        {"expert": "state", "weight": 1.0},
        {"expert": "history", "weight": {"value": 1.0, "after_failure": 0.0}},
        {"expert": "recovery", "foreach": "failures", "weight": 1.5},
    ]}
    recovery, state = diagnosis.sub_graphs(graph)
    assert recovery == {"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "weight": 1.5}]}
    assert state == {"base": "prior", "terms": [{"expert": "state", "weight": 1.0}]}  # history is off after a failure


def test_generators_are_per_entry_and_deterministic():
    a = torch.rand(3, generator=diagnosis.generator(0, "do", 1, "ccdp"))
    b = torch.rand(3, generator=diagnosis.generator(0, "do", 1, "ccdp"))
    c = torch.rand(3, generator=diagnosis.generator(0, "do", 2, "ccdp"))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_proportion_carries_a_wilson_interval():
    p = diagnosis.proportion(40, 400)
    assert p["p"] == 0.1 and p["ci"][0] < 0.1 < p["ci"][1]
