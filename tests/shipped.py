"""The shipped recipes, as test parameters: every method file of every task folder (a folder whose name starts
with _ holds shared parts), those of an optional extra's tasks skipped where the extra is not installed."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parents[1] / "recipes"
EXTRA_MODULE = {"metaworld_": "metaworld"}  # task-name prefix -> the module its extra installs


def task_folders() -> list[Path]:
    return sorted(p for p in RECIPES.iterdir() if p.is_dir() and not p.name.startswith("_"))


def _installed(task: str) -> bool:
    return all(importlib.util.find_spec(module) is not None
               for prefix, module in EXTRA_MODULE.items() if task.startswith(prefix))


def method_recipes(params: bool = True) -> list:
    paths = [p for folder in task_folders() for p in sorted(folder.glob("*.yaml")) if not p.name.startswith("_")]
    if not params:
        return paths
    return [pytest.param(p, id=f"{p.parent.name}/{p.stem}",
                         marks=pytest.mark.skipif(not _installed(p.parent.name), reason="extra not installed"))
            for p in paths]
