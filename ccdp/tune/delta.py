"""The tuned recipe that ``ccdp tune`` writes: a delta of the recipe file the run was trained from.

``tuned.yaml`` extends that file (``RUN/source.txt``; the run's resolved ``recipe.yaml`` when the file has changed
since) and gives the tuned sections in full: ``graph``, ``candidates``, ``sampler`` whole (a list such as
``graph.terms`` merges as a whole), ``failures`` and ``selector`` by the keys tuned, and the run's
``train.seed`` where it was given on top of the file (``ccdp reproduce --train-seeds``). When the run was trained
with ``--quick``, they go under ``quick:``, since they were chosen on the quick experts: ``ccdp run tuned.yaml
--quick`` (or ``ccdp train``) then gives the tuned run, and the full-size recipe is left as it was. The file is
checked on writing: loaded back, its sampling side is the tuned one.
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from ccdp.config.load import load_recipe
from ccdp.errors import CCDPError
from ccdp.evaluate.settings import SAMPLING_KEYS, _trained_part, sampling_recipe
from ccdp.runs.loading import TrainedRun
from ccdp.util.files import atomic_write
from ccdp.util.records import first_difference


def trained_from(run: TrainedRun) -> tuple[Path, bool, dict]:
    """(the recipe file the run's experts were trained from, whether with ``--quick``, the training seed it was
    given on top: ``{"seed": S}`` or ``{}``): the file in ``RUN/source.txt`` when it still gives the run's
    training, loaded as is or quick, with the run's ``train.seed`` (``ccdp reproduce --train-seeds`` sets it);
    else the run's own ``recipe.yaml`` (as is)."""
    source = run.path / "source.txt"
    seed = run.recipe.cfg.get("train", {}).get("seed")
    if source.is_file():
        original = Path(source.read_text().strip())
        if original.is_file():
            trained = _trained_part(run.recipe.cfg)
            for quick in (False, True):
                for given in [{}] + ([{"seed": seed}] if seed is not None else []):
                    try:
                        candidate = load_recipe(original, quick=quick,
                                                overrides=[f"train.seed={v}" for v in given.values()])
                    except CCDPError:
                        return run.path / "recipe.yaml", False, {}
                    if first_difference(trained, _trained_part(candidate.cfg)) is None:
                        return original, quick, given
    return run.path / "recipe.yaml", False, {}


def tuned_sections(tuned: dict, overrides: list[str]) -> dict:
    """The sections the overrides touch, as the tuned recipe ``tuned`` (its resolved cfg) holds them."""
    sections: dict = {}
    for item in overrides:
        top, _, rest = item.partition("=")[0].partition(".")
        top = top.split("[")[0]
        below = SAMPLING_KEYS.get(top)
        if below is None:
            sections[top] = tuned.get(top)
        else:
            key = rest.split(".")[0].split("[")[0]
            sections.setdefault(top, {})[key] = tuned[top][key]
    return sections


def write_tuned_recipe(run: TrainedRun, overrides: list[str], path: Path, best: dict) -> Path:
    """Write ``tuned.yaml`` (module docstring) at ``path``; returns it."""
    original, quick, seed = trained_from(run)
    expected = sampling_recipe(run, overrides).cfg
    sections = tuned_sections(expected, overrides)
    relative = os.path.relpath(original.resolve(), path.parent.resolve())
    body: dict = {"extends": relative}
    given = {**({"train": seed} if seed else {}), **sections}  # the run's training seed, so the delta trains it
    if quick:
        body["quick"] = given
    else:
        body.update(given)
    header = (f"# ccdp tune {run.path} --split val: trial {best['trial']} of {best['trials_finished']}, val success "
              f"{best['val_success']:.3f} on {best['val_episodes']} episodes (hand-set: "
              f"{'-' if best.get('hand_set_val_success') is None else format(best['hand_set_val_success'], '.3f')})."
              f"\n# Sampling-side keys only: the experts of {original.name}"
              f"{' (--quick)' if quick else ''} as trained.\n")
    text = header + yaml.safe_dump(body, sort_keys=False, default_flow_style=None)
    atomic_write(path, lambda tmp: tmp.write_text(text))
    loaded = load_recipe(path, quick=quick).cfg
    trained = first_difference(_trained_part(run.recipe.cfg), _trained_part(loaded))
    if trained is not None:
        raise RuntimeError(f"{path}: the tuned recipe would not train the run's experts ({trained})")
    for top in sections:
        difference = first_difference(expected.get(top), loaded.get(top), top)
        if difference is not None:
            raise RuntimeError(f"{path}: the tuned recipe does not load back as tuned ({difference})")
    return path
