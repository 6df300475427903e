"""The README's first command, `ccdp reproduce --quick --out DIR`, finds the shipped recipes without --recipes."""

from pathlib import Path

from ccdp.cli.parser import main
from ccdp.reproduce.jobs import default_recipes_dir, default_tasks
from ccdp.reproduce.report import PAPER_TASKS

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_recipes_are_the_repositorys():
    assert default_recipes_dir() == ROOT / "recipes"
    assert sorted(default_tasks(default_recipes_dir())) == sorted(PAPER_TASKS)


def test_reproduce_without_recipes_plans_every_paper_task(tmp_path, capsys):
    """A bad --jobs is refused after the jobs are planned from the default recipes (every recipe loaded and
    validated): reaching that message means the default folder was found and holds valid recipes."""
    out = tmp_path / "out"
    assert main(["reproduce", "--quick", "--out", str(out), "--jobs", "0"]) == 2
    assert capsys.readouterr().err.strip() == "error: --jobs: must be >= 1, got 0"
    assert not out.exists()
