"""``ccdp compare`` on real results JSONs: two methods' runs evaluated on the same scenarios, compared episode by
episode (the command as a user types it, and the library function behind it)."""

import json

import pytest

from ccdp.cli.parser import main
from ccdp.errors import CCDPError
from ccdp.evaluate.compare import compare_results, format_comparison
from tiny_runs import tiny_reach2d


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


def compare(capsys, a, b):
    """``ccdp compare A B``: (exit status, stdout lines, stderr lines)."""
    capsys.readouterr()
    status = main(["compare", str(a), str(b)])
    out, err = capsys.readouterr()
    return status, out.splitlines(), err.strip().splitlines()


def test_the_paired_difference_is_the_mean_of_the_per_episode_differences(two_methods, capsys):
    a, b = (json.loads(two_methods[m].read_text()) for m in ("dp", "dp_star"))
    status, lines, _ = compare(capsys, two_methods["dp"], two_methods["dp_star"])
    assert status == 0 and len(lines) == 4
    diff = sum(a["attempts"]) / 8 - sum(b["attempts"]) / 8
    assert lines[2].startswith(f"paired A − B, attempts: {diff:+.3f}, 95 % interval [")
    assert lines[3].startswith("paired A − B, successes: ")
    assert lines[0].startswith("A: reach2d dp ") and f"attempts {sum(a['attempts']) / 8:.2f} ± " in lines[0]
    assert lines[1].startswith("B: reach2d dp_star ")
    assert "(8 test episodes, 1 file(s))" in lines[0]
    won = [x for x, s in zip(a["attempts"], a["successes"]) if s]
    won_mean = f"{sum(won) / len(won):.2f}" if won else "—"
    assert f"(successful episodes {won_mean})" in lines[0]


def test_the_library_returns_the_numbers_the_command_prints(two_methods, capsys):
    a, b = (json.loads(two_methods[m].read_text()) for m in ("dp", "dp_star"))
    comparison = compare_results([two_methods["dp"]], [two_methods["dp_star"]])
    assert comparison["A"]["method"] == "dp" and comparison["B"]["method"] == "dp_star"
    assert comparison["A"]["episodes"] == 8 and comparison["A"]["files"] == [str(two_methods["dp"])]
    assert comparison["A"]["success_rate"] == pytest.approx(sum(a["successes"]) / 8)
    assert comparison["A"]["success_ci95"] == a["success_ci95"]  # ccdp eval's Wilson interval
    diffs = [x - y for x, y in zip(a["attempts"], b["attempts"])]
    paired = comparison["paired"]["attempts"]
    assert paired["mean"] == pytest.approx(sum(diffs) / 8)
    assert paired["ci95"] == pytest.approx([paired["mean"] - paired["half_width"], paired["mean"] + paired["half_width"]])
    _, lines, _ = compare(capsys, two_methods["dp"], two_methods["dp_star"])
    assert format_comparison(comparison).splitlines() == lines


def test_lists_are_pooled_pair_by_pair(two_methods, capsys):
    """A = dp twice, B = dp_star twice: the pooled paired difference is the single pair's (16 episodes)."""
    dp, dp_star = str(two_methods["dp"]), str(two_methods["dp_star"])
    status, lines, _ = compare(capsys, dp, dp_star)
    single = lines[2].split(",")[1]
    status, lines, _ = compare(capsys, f"{dp},{dp}", f"{dp_star},{dp_star}")
    assert status == 0 and "(16 test episodes, 2 file(s))" in lines[0] and lines[2].split(",")[1] == single
    status, lines, _ = compare(capsys, f"{dp},{dp_star}", f"{dp},{dp_star}")  # the i-th with the i-th: all zero
    assert status == 0 and "attempts: +0.000, 95 % interval [+0.000, +0.000]" in "\n".join(lines)
    status, lines, err = compare(capsys, f"{dp},{dp}", dp_star)
    assert status == 2 and lines == []
    assert len(err) == 1 and err[0].startswith(f"error: {dp_star}: 1 file(s), A has 2") and "pair them one to one" in err[0]


def test_itself_the_difference_is_zero_and_other_scenarios_are_refused(two_methods, capsys):
    status, lines, _ = compare(capsys, two_methods["dp"], two_methods["dp"])
    assert status == 0 and "attempts: +0.000, 95 % interval [+0.000, +0.000]" in "\n".join(lines)
    status, lines, err = compare(capsys, two_methods["dp"], two_methods["other"])
    assert status == 2 and lines == []
    assert len(err) == 1 and err[0].startswith(f"error: {two_methods['other']}: scenarios: not the scenarios of "
                                               f"{two_methods['dp']}")
    with pytest.raises(CCDPError, match="scenarios: not the scenarios of"):
        compare_results([two_methods["dp"]], [two_methods["other"]])


def test_a_file_that_is_not_a_results_json_exits_2_naming_it(two_methods, tmp_path, capsys):
    recipe_like = tmp_path / "recipe.json"
    recipe_like.write_text('{"task": "reach2d"}')
    status, lines, err = compare(capsys, two_methods["dp"], recipe_like)
    assert status == 2 and lines == []
    assert err == [f"error: {recipe_like}: method: missing (not a results JSON of ccdp eval or ccdp run)"]
    broken = tmp_path / "broken.json"
    broken.write_text('{"task": ')
    status, _, err = compare(capsys, broken, two_methods["dp"])
    assert status == 2 and len(err) == 1 and err[0].startswith(f"error: {broken}: damaged JSON (")
    missing = tmp_path / "absent.json"
    status, _, err = compare(capsys, two_methods["dp"], missing)
    assert status == 2 and len(err) == 1 and err[0].startswith(f"error: {missing}: cannot read it (")
    odd = json.loads(two_methods["dp"].read_text()) | {"attempts": "many"}
    (tmp_path / "odd.json").write_text(json.dumps(odd))
    status, _, err = compare(capsys, two_methods["dp"], tmp_path / "odd.json")
    assert status == 2 and len(err) == 1 and err[0].startswith(f"error: {tmp_path / 'odd.json'}: attempts: ")
