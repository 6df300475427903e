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


def test_few_step_tasks_keep_their_recovery_synthesis_and_a_ddpm_twin():
    """DO, BP and OP sample with DPM-Solver++(2M) at 16 steps (OP at quick size: 8, with 16 candidates) while
    their recovery data is still synthesized with 100-step DDPM (so the experts train as the paper's setting
    does); each ``*_ddpm.yaml`` is that recipe with the paper's sampler, and nothing else changed."""
    from ccdp.config.load import load_recipe

    root = Path(default_recipes_dir())
    for task in ("door_opening", "button_pressing", "object_packing"):
        for quick in (False, True):
            shipped = load_recipe(root / task / "ccdp.yaml", quick=quick)
            steps = 8 if (task, quick) == ("object_packing", True) else 16
            assert shipped.sampler["type"] == "dpm_solver" and shipped.sampler["steps"] == steps
            assert shipped.experts["recovery"]["data"]["sampler"]["type"] == "ddpm"
            paper = load_recipe(root / task / "ccdp_ddpm.yaml", quick=quick)
            assert paper.sampler["type"] == "ddpm" and "steps" not in paper.sampler
            assert paper.experts == shipped.experts and paper.graph == shipped.graph
