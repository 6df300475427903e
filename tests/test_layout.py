"""The package's layout: stage folders whose imports point one way (README, Layout).

A module may import its own stage and the stages listed before it, never a later one — lazy imports inside
functions included."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "ccdp"
ORDER = ["errors", "keys", "tdio", "util", "diffusion", "experts", "composers", "tasks", "config", "demos", "runs",
         "policy", "train", "evaluate", "tune", "reproduce", "cli"]


def _stage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "ccdp" and len(parts) > 1 else None


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"ccdp.{a.name}" for a in node.names] if node.module == "ccdp" else [node.module]
            yield from ((node.lineno, n) for n in names)
        elif isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)


def test_every_module_belongs_to_a_stage():
    stages = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
              if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists())) and not p.name.startswith("__")}
    assert stages == set(ORDER)


def test_imports_point_one_way():
    backwards = []
    for path in PACKAGE.rglob("*.py"):
        own = _stage(".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts))
        if own in (None, "__init__", "__main__"):
            continue
        for line, target in _imports(path):
            stage = _stage(target)
            if stage in ORDER and ORDER.index(stage) > ORDER.index(own):
                backwards.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {own} imports {target}")
    assert backwards == []


def test_the_checker_sees_a_backward_import(tmp_path):
    """The check itself: a later stage's import inside a function of an earlier one is found."""
    bad = tmp_path / "mod.py"
    bad.write_text("def f():\n    from ccdp.cli.parser import main\n")
    assert [(line, _stage(t)) for line, t in _imports(bad)] == [(2, "cli")]
