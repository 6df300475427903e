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
    assert lines[0].startswith("A: reach2d dp ") and f"attempts {sum(a['attempts']) / 8:.2f} ± " in lines[0]
    assert "(8 test episodes, 1 file(s))" in lines[0]
    won = [x for x, s in zip(a["attempts"], a["successes"]) if s]
    won_mean = f"{sum(won) / len(won):.2f}" if won else "—"
    assert f"(successful episodes {won_mean})" in lines[0]


def test_lists_are_pooled_pair_by_pair(two_methods, capsys):
    """A = dp twice, B = dp_star twice: the pooled paired difference is the single pair's (16 episodes)."""
    dp, dp_star = str(two_methods["dp"]), str(two_methods["dp_star"])
    assert paired_results.main([dp, dp_star]) == 0
    single = capsys.readouterr().out.splitlines()[2].split(",")[1]
    assert paired_results.main([f"{dp},{dp}", f"{dp_star},{dp_star}"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "(16 test episodes, 2 file(s))" in lines[0] and lines[2].split(",")[1] == single
    assert paired_results.main([f"{dp},{dp_star}", f"{dp},{dp_star}"]) == 0  # the i-th with the i-th: all zero
    assert "attempts: +0.000, 95 % interval [+0.000, +0.000]" in capsys.readouterr().out
    assert paired_results.main([f"{dp},{dp}", dp_star]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pair them one to one" in err[0]


def test_itself_the_difference_is_zero_and_other_scenarios_are_refused(two_methods, capsys):
    assert paired_results.main([str(two_methods["dp"]), str(two_methods["dp"])]) == 0
    assert "attempts: +0.000, 95 % interval [+0.000, +0.000]" in capsys.readouterr().out
    assert paired_results.main([str(two_methods["dp"]), str(two_methods["other"])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{two_methods['other']}: scenarios: not the scenarios of")


def test_a_file_that_is_not_a_results_json_exits_2_naming_it(two_methods, tmp_path, capsys):
    recipe_like = tmp_path / "recipe.json"
    recipe_like.write_text('{"task": "reach2d"}')
    assert paired_results.main([str(two_methods["dp"]), str(recipe_like)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"{recipe_like}: method: missing (not a results JSON of ccdp eval or ccdp run)"]
