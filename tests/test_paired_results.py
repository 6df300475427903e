"""benchmarks/paired_results.py on real results JSONs: two methods' runs evaluated on the same scenarios."""

import importlib.util
import json
from pathlib import Path

import pytest

from ccdp.cli import main
from tiny_runs import tiny_reach2d

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "paired_results.py"
_spec = importlib.util.spec_from_file_location("paired_results", _PATH)
paired_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(paired_results)


@pytest.fixture(scope="module")
def two_methods(tmp_path_factory):
    """Tiny reach2d DP and DP* runs, each evaluated with ``ccdp eval --episodes 8`` (the same scenarios)."""
    tmp = tmp_path_factory.mktemp("paired")
    files = {}
    for method in ("dp", "dp_star"):
        assert main(["train", str(tiny_reach2d(tmp, method)), "--out", str(tmp / method)]) == 0
        files[method] = tmp / f"{method}.json"
        assert main(["eval", str(tmp / method), "--episodes", "8", "--out", str(files[method])]) == 0
    assert main(["eval", str(tmp / "dp"), "--episodes", "8", "--seed", "1", "--out", str(tmp / "other.json")]) == 0
    files["other"] = tmp / "other.json"
    return files


def test_the_paired_difference_is_the_mean_of_the_per_episode_differences(two_methods, capsys):
    a, b = (json.loads(two_methods[m].read_text()) for m in ("dp", "dp_star"))
    assert paired_results.main([str(two_methods["dp"]), str(two_methods["dp_star"])]) == 0
    lines = capsys.readouterr().out.splitlines()
    diff = sum(a["attempts"]) / 8 - sum(b["attempts"]) / 8
    assert lines[2].startswith(f"paired A − B, attempts: {diff:+.3f}, 95 % interval [")
    assert f"attempts {sum(a['attempts']) / 8:.2f} ± " in lines[0] and "(8 test episodes)" in lines[0]


def test_itself_the_difference_is_zero_and_other_scenarios_are_refused(two_methods, capsys):
    assert paired_results.main([str(two_methods["dp"]), str(two_methods["dp"])]) == 0
    assert "attempts: +0.000, 95 % interval [+0.000, +0.000]" in capsys.readouterr().out
    assert paired_results.main([str(two_methods["dp"]), str(two_methods["other"])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{two_methods['other']}: scenarios: not the scenarios of")
