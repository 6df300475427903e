"""``ccdp tune``: an Optuna search of a trained run's sampling side, each trial evaluated on the val split.

Nothing is retrained: a trial is the run under sampling-side overrides (:mod:`ccdp.evaluate.settings`, the
``ccdp eval --set`` path), evaluated on the first ``episodes`` scenarios of the val stream, the same scenarios
for every trial (common random numbers: two trials differ by their settings, not by their scenarios).

- **Sampler**: Optuna's TPE. The first trial is the hand-set recipe itself (where the space holds its values),
  so the study's best is never below it on val. Trial *n*'s sampler is seeded from (``seed``, *n*), so a study
  resumed after an interrupt asks what the uninterrupted one would have asked.
- **Pruning**: the episodes are evaluated in ``rungs`` batches; after each, the trial reports its success so far
  and Optuna's median pruner stops it when it is below the median of earlier trials at that count (after
  ``PRUNER_STARTUP`` complete trials). A pruned trial's partial success is not its value.
- **Objective**: the val success rate; among equal rates the best trial is the one with fewer mean attempts,
  then the earlier one.
- **Storage**: ``OUT/study.db`` (SQLite, Optuna's RDB storage). A second call with the same ``OUT`` resumes:
  it runs trials until ``trials`` are complete or pruned. It refuses an ``OUT`` whose study was made for
  another run, space, split, episode count or seed.

Written to ``OUT`` after every trial: ``trials.csv`` (one row per trial: its settings, val success and Wilson
interval, mean attempts, ε̂ evaluations per attempt, seconds) and ``best.json`` (the best trial's overrides and
the ``ccdp eval`` command that measures it on the test split). At the end: ``tuned.yaml``, the tuned recipe as
a delta of the run's own recipe file (:mod:`ccdp.tune.delta`), and ``importance.png``, Optuna's parameter
importances (fANOVA) as a bar chart.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

from ccdp.config.seeds import derive
from ccdp.errors import CCDPError
from ccdp.evaluate.metrics import wilson_interval
from ccdp.evaluate.rollout import evaluate
from ccdp.evaluate.settings import with_sampling_overrides
from ccdp.runs.loading import TrainedRun, load_run
from ccdp.tune.space import Param, current_value, default_space, override, read_space_file, parse_space
from ccdp.util.files import atomic_write, write_json

STUDY_NAME = "ccdp-tune"
STORAGE_FILE = "study.db"
PRUNER_STARTUP = 5  # complete trials before the median pruner stops any
SPLITS = ("val",)


def _optuna():
    try:
        import optuna
    except ImportError:
        raise CCDPError("ccdp tune needs Optuna: pip install -e '.[tune]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def resolve_space(run: TrainedRun, space_file: str | Path | None) -> tuple[list[Param], str]:
    """The space (``--space FILE``, else the recipe's ``tune:`` section, else the default) and where it came from."""
    if space_file is not None:
        return read_space_file(space_file), str(space_file)
    own = run.recipe.cfg.get("tune")
    if own:
        return parse_space(own, source=str(run.path / "recipe.yaml")), "the recipe's tune: section"
    return default_space(run.recipe.cfg), "the default space of a CCDP graph"


def check_space(run: TrainedRun, params: list[Param]) -> None:
    """Every end of every range and every choice must give a recipe the run accepts (a :class:`CCDPError` naming
    the key and the value otherwise), so that a bad space is refused before the first trial.

    Each is checked with the other keys at their first values (a range's low end, a list's first choice), so
    keys that only make sense together (``weight.adaptive`` and its ``weight.ratio``) are checked together."""
    ends = {p.key: [int(v) if p.kind == "int" else v for v in (p.choices if p.kind == "choice" else (p.low, p.high))]
            for p in params}
    firsts = {key: override(key, values[0]) for key, values in ends.items()}
    try:
        with_sampling_overrides(run, list(firsts.values()))
    except CCDPError as error:  # name the key whose first value fails alone, else the first values together
        for key, value in ends.items():
            try:
                with_sampling_overrides(run, [firsts[key]])
            except CCDPError:
                raise CCDPError(f"search space: {key} = {value[0]!r} is not a setting the run accepts: "
                                f"{error}") from None
        raise CCDPError(f"search space: its first values together ({' '.join(firsts.values())}) are not a "
                        f"setting the run accepts: {error}") from None
    for p in params:
        others = [firsts[q.key] for q in params if q.key != p.key]
        for value in ends[p.key]:
            try:
                with_sampling_overrides(run, [*others, override(p.key, value)])
            except CCDPError as error:
                raise CCDPError(f"search space: {p.key} = {value!r} is not a setting the run accepts: "
                                f"{error}") from None


def hand_set(run: TrainedRun, params: list[Param]) -> dict[str, Any] | None:
    """The recipe's own values as Optuna parameters (choices by index), or None if the space does not hold them."""
    values = {}
    for p in params:
        v = p.optuna_value(current_value(run.recipe.cfg, p.key))
        if v is None:
            return None
        values[p.key] = v
    return values


def check_split(split: str) -> None:
    """Refuse any split but val: the test split is for the number reported after tuning."""
    if split not in SPLITS:
        raise CCDPError(f"--split: ccdp tune chooses settings on the val split only, got {split!r} (the test split "
                        "is for the number reported after tuning)")


def tune(run_path: str | Path, out: str | Path, *, trials: int, episodes: int, split: str = "val",
         space_file: str | Path | None = None, rungs: int = 4, seed: int = 0, workers: int = 1,
         echo=print) -> dict:
    """Search the sampling side of the run at ``run_path`` (module docstring); returns ``best.json``'s content."""
    check_split(split)
    if trials < 1 or episodes < 1 or rungs < 1:
        raise CCDPError("--trials, --episodes and --rungs must be >= 1")
    optuna = _optuna()
    run = load_run(run_path)
    params, origin = resolve_space(run, space_file)
    check_space(run, params)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    identity = {"run": str(Path(run_path).resolve()), "split": split, "episodes": int(episodes), "seed": int(seed),
                "space": [p.describe() for p in params]}
    storage = f"sqlite:///{(out / STORAGE_FILE).resolve()}"
    study = _open_study(optuna, storage, identity, out)
    batch = max(1, math.ceil(episodes / rungs))
    if not study.trials:
        start = hand_set(run, params)
        if start is not None:
            study.enqueue_trial(start, user_attrs={"hand_set": True})
    echo(f"tuning {run.recipe.task}/{run.recipe.method} on {episodes} {split} episodes, {trials} trials; space "
         f"({origin}):")
    for p in params:
        echo(f"  {p.describe()}")

    def objective(trial) -> float:
        values = {p.key: p.suggest(trial) for p in params}
        overrides = [override(p.key, values[p.key]) for p in params]
        trial.set_user_attr("overrides", overrides)
        tuned = with_sampling_overrides(run, overrides)
        began = time.perf_counter()

        def after_batch(done: int, successes: int) -> None:
            if done < episodes:
                trial.report(successes / done, step=done)
                if trial.should_prune():
                    trial.set_user_attr("seconds", time.perf_counter() - began)
                    trial.set_user_attr("episodes", done)
                    raise optuna.TrialPruned()

        result = evaluate(tuned, episodes, seed, batch_size=batch, progress=False, split=split, workers=workers,
                          after_batch=after_batch)
        trial.set_user_attr("seconds", time.perf_counter() - began)
        trial.set_user_attr("episodes", episodes)
        trial.set_user_attr("mean_attempts", result["mean_attempts"])
        trial.set_user_attr("evaluations_per_attempt", result["denoiser_evaluations_per_attempt"])
        return result["success_rate"]

    while (done := _finished(study, optuna)) < trials:
        number = len(study.trials)
        sampler = optuna.samplers.TPESampler(seed=derive(seed, f"tune trial {number}"))
        study = optuna.load_study(study_name=STUDY_NAME, storage=storage, sampler=sampler,
                                  pruner=optuna.pruners.MedianPruner(n_startup_trials=PRUNER_STARTUP))
        study.optimize(objective, n_trials=1, catch=(CCDPError,))
        last = study.trials[-1]
        echo(_trial_line(last, done + 1, trials, optuna, _best(study, optuna)))
        _write_tables(study, params, out, run, optuna)
    best = _write_tables(study, params, out, run, optuna)
    from ccdp.tune.delta import write_tuned_recipe

    best["tuned_recipe"] = str(write_tuned_recipe(run, best["overrides"], out / "tuned.yaml", best))
    plot, best["importances"] = _importance_plot(study, optuna, out / "importance.png")
    write_json(best, out / "best.json")
    if plot:
        echo(f"-> {plot}")
    echo(f"-> {out / 'trials.csv'}\n-> {out / 'tuned.yaml'}\n-> {out / 'best.json'}")
    echo(f"test it: {best['test_command']}")
    return best


def _open_study(optuna, storage: str, identity: dict, out: Path):
    try:
        study = optuna.create_study(study_name=STUDY_NAME, storage=storage, direction="maximize",
                                    load_if_exists=True)
    except Exception as error:  # a file that is not an Optuna database
        raise CCDPError(f"--out {out}: {STORAGE_FILE} is not an Optuna study ({type(error).__name__})") from None
    held = study.user_attrs.get("identity")
    if held is None:
        study.set_user_attr("identity", identity)
    elif held != identity:
        changed = next(k for k in identity if held.get(k) != identity[k])
        raise CCDPError(f"--out {out}: holds a study of another {changed} ({held.get(changed)!r}, now "
                        f"{identity[changed]!r}); give another --out to start a new one")
    _mark_interrupted(study, optuna)
    return study


def _mark_interrupted(study, optuna) -> None:
    """A trial left RUNNING by an interrupted call is failed, so that the resumed study does not count it."""
    for trial in study.trials:
        if trial.state == optuna.trial.TrialState.RUNNING:
            study._storage.set_trial_state_values(trial._trial_id, optuna.trial.TrialState.FAIL)


def _finished(study, optuna) -> int:
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return sum(t.state in states for t in study.trials)


def _best(study, optuna):
    """The complete trial of highest value, then fewest mean attempts, then the earliest; None if none."""
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        return None
    return min(complete, key=lambda t: (-t.value, t.user_attrs.get("mean_attempts", math.inf), t.number))


def _trial_line(trial, done: int, total: int, optuna, best) -> str:
    state = trial.state.name.lower()
    settings = " ".join(trial.user_attrs.get("overrides", []))
    if trial.state == optuna.trial.TrialState.COMPLETE:
        what = f"success {trial.value:.2f}"
    elif trial.state == optuna.trial.TrialState.PRUNED:
        what = f"pruned after {trial.user_attrs.get('episodes', '?')} episodes"
    else:
        what = state
    lead = f"best {best.value:.2f} (trial {best.number})" if best is not None else "no complete trial yet"
    return f"trial {trial.number} [{done}/{total}]: {what}; {lead}  {settings}"


def _write_tables(study, params: list[Param], out: Path, run: TrainedRun, optuna) -> dict:
    """``trials.csv`` and ``best.json`` as they stand; returns the best trial's record."""
    header = ["trial", "state", "val_success", "ci95_low", "ci95_high", "episodes", "mean_attempts",
              "evaluations_per_attempt", "seconds", "hand_set", *[p.key for p in params]]
    rows = []
    for t in study.trials:
        episodes = t.user_attrs.get("episodes")
        ci = (wilson_interval(round(t.value * episodes), episodes)
              if t.value is not None and episodes else (None, None))
        settings = {o.split("=", 1)[0]: o.split("=", 1)[1] for o in t.user_attrs.get("overrides", [])}
        rows.append([t.number, t.state.name.lower(), t.value, ci[0], ci[1], episodes,
                     t.user_attrs.get("mean_attempts"), t.user_attrs.get("evaluations_per_attempt"),
                     t.user_attrs.get("seconds"), bool(t.user_attrs.get("hand_set", False)),
                     *[settings.get(p.key) for p in params]])

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            writer.writerows(rows)

    atomic_write(out / "trials.csv", write)
    best = _best(study, optuna)
    if best is None:
        return {"trial": None, "overrides": []}
    episodes = best.user_attrs["episodes"]
    hand = next((t for t in study.trials if t.user_attrs.get("hand_set")
                 and t.state == optuna.trial.TrialState.COMPLETE), None)
    overrides = best.user_attrs["overrides"]
    quoted = " ".join(f"--set '{o}'" for o in overrides)
    record = {
        "run": str(run.path), "task": run.recipe.task, "method": run.recipe.method,
        "trial": best.number, "val_success": best.value,
        "val_ci95": wilson_interval(round(best.value * episodes), episodes), "val_episodes": episodes,
        "mean_attempts": best.user_attrs.get("mean_attempts"), "overrides": overrides,
        "hand_set_val_success": hand.value if hand is not None else None,
        "trials_finished": _finished(study, optuna),
        "eval_minutes": sum(t.user_attrs.get("seconds", 0.0) for t in study.trials) / 60,  # the trials' wall time
        "test_command": f"ccdp eval {run.path} --split test --out tuned_test.json {quoted}",
    }
    write_json(record, out / "best.json")
    return record


def _importance_plot(study, optuna, path: Path) -> tuple[Path | None, dict | None]:
    """Optuna's fANOVA importances of the complete trials, and their bar chart (None when they cannot be
    computed: fewer than two complete trials or no value varied; the chart also needs matplotlib)."""
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(complete) < 2 or len({t.value for t in complete}) < 2:
        return None, None
    try:
        importances = {k: float(v) for k, v in optuna.importance.get_param_importances(study).items()}
    except (RuntimeError, ValueError):
        return None, None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None, importances
    names = list(importances)[::-1]
    fig, ax = plt.subplots(figsize=(7, 0.5 + 0.45 * len(names)))
    ax.barh(names, [importances[n] for n in names], color="tab:blue")
    ax.set_xlabel("importance for val success (fANOVA)")
    ax.set_title(f"ccdp tune: {len(complete)} complete trials")
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    return path, importances
