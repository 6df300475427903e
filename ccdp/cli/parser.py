"""The ``ccdp`` command line.

Bad input (a :class:`~ccdp.errors.CCDPError`) is reported as one line,
``error: <message>``, on stderr with exit status 2; argparse usage errors exit
2 too, Ctrl-C exits 130. Any other exception is a bug and keeps its traceback.

The handlers (:mod:`ccdp.cli.commands`) are the command-line glue only: they check every flag (numbers as
strictly as recipe numbers, :mod:`ccdp.config.checks`) and every target on disk *before the first write*, then
call the library (``record_demos``/``save_demos``, ``train_run``, ``evaluate``, ``compare_results``,
``run_recipe``, ``reproduce``), which knows nothing of argparse. Heavy modules are imported inside the handlers
so that ``ccdp --help`` stays fast.

Files on disk: a target that exists is refused without ``--overwrite``; ``--overwrite`` replaces a run
whole (built in a fresh sibling directory, then renamed into place); nothing writes over a run's own files
(``recipe.yaml``, ``experts/``, ``demos/``, ...) from outside.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from ccdp.cli.commands import (
    cli_compare,
    cli_demos,
    cli_demos_export,
    cli_demos_import,
    cli_eval,
    cli_plot_train,
    cli_recipe_check,
    cli_render,
    cli_reproduce,
    cli_run,
    cli_tasks,
    cli_train,
    cli_tune,
)
from ccdp.errors import CCDPError

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def _add_set(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a recipe value (omegaconf dotlist, e.g. --set train.epochs=5); repeatable")


def _add_quick(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="merge the recipe's 'quick' section over it (a small, fast variant)")


def _add_device(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", default="cpu", metavar="cpu|cuda|cuda:N",
                        help="where the networks train and sample (default: cpu; the MuJoCo scenes step on the CPU)")


def _add_workers(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", default="1", metavar="W",
                        help="evaluation processes the scenes are spread over (default 1; results do not depend on it)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ccdp", description="Compose conditional diffusion policies (CCDP): recipes, training, evaluation.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    demos = commands.add_parser("demos", help="record scripted, successful demonstrations of a task",
                                description="Run the task's scripted demonstrator and save the demonstrations "
                                            "(a TensorDict memmap) to DIR: of TASK, or with the task, horizon, "
                                            "episodes and seed of --recipe.")
    demos.add_argument("task", metavar="TASK", nargs="?", help="a registered task (see 'ccdp tasks')")
    demos.add_argument("--recipe", metavar="RECIPE", help="take task, horizon, demos.episodes and seed from a recipe")
    demos.add_argument("--episodes", metavar="N", help="number of demonstrations (default with --recipe: "
                                                       "its demos.episodes)")
    demos.add_argument("--seed", metavar="S", help="seed of the scenarios (default: the recipe's seed, else 0)")
    demos.add_argument("--out", required=True, metavar="DIR", help="output folder")
    demos.add_argument("--overwrite", action="store_true", help="replace a dataset already in DIR")
    _add_set(demos)
    _add_quick(demos)
    demos.set_defaults(handler=cli_demos)

    # `ccdp demos export ...` / `ccdp demos import ...` (main() routes the two words to these parsers)
    export = commands.add_parser("demos-export", help="write a demonstration dataset as a Minari dataset "
                                 "(also: ccdp demos export)", description="Write a ccdp demonstration dataset as a "
                                 "Minari dataset (the gym extra): one Minari episode per demonstration, one step "
                                 "per decision.")
    export.add_argument("demos", metavar="DEMOS", help="a ccdp demonstration dataset folder")
    export.add_argument("--format", default="minari", choices=["minari"], help="output format (default minari)")
    export.add_argument("--out", required=True, metavar="DIR", help="output folder (the Minari dataset)")
    export.add_argument("--overwrite", action="store_true", help="replace a dataset already in DIR")
    export.set_defaults(handler=cli_demos_export)
    imp = commands.add_parser("demos-import", help="read a Minari dataset into a demonstration dataset "
                              "(also: ccdp demos import)", description="Read a Minari dataset written by "
                              "'ccdp demos export' into a ccdp demonstration dataset for TASK.")
    imp.add_argument("source", metavar="DIR", help="a Minari dataset folder")
    imp.add_argument("--task", required=True, metavar="TASK", help="the task the demonstrations are for")
    imp.add_argument("--out", required=True, metavar="DEMOS", help="output folder (a ccdp dataset)")
    imp.add_argument("--overwrite", action="store_true", help="replace a dataset already in DEMOS")
    imp.set_defaults(handler=cli_demos_import)

    train = commands.add_parser("train", help="train every expert of a recipe",
                                description="Train every expert the recipe declares (synthesizing recovery data "
                                            "where the recipe asks for it) into the run folder RUN.")
    train.add_argument("recipe", metavar="RECIPE", help="recipe YAML file")
    train.add_argument("--out", required=True, metavar="RUN", help="run folder (checkpoints, logs, resolved recipe)")
    _add_set(train)
    train.add_argument("--resume", action="store_true",
                       help="continue a run: keep the experts the recipe leaves unchanged, retrain the others")
    train.add_argument("--overwrite", action="store_true", help="replace a run already in RUN, whole")
    _add_quick(train)
    train.add_argument("--demos", metavar="DIR",
                       help="demonstrations to train on (default: RUN/demos, recorded there from the recipe if absent)")
    _add_device(train)
    train.add_argument("--logger", default="csv", metavar="csv|tensorboard|wandb|none",
                       help="TorchRL logger of the training curves beside RUN/train_log.csv (default csv: RUN/logs/)")
    train.set_defaults(handler=cli_train)

    evaluate = commands.add_parser("eval", help="seeded evaluation of a trained run",
                                   description="Roll out N seeded scenarios with a trained run and write the "
                                               "results JSON. --set changes sampling-side recipe keys for this "
                                               "evaluation only (the experts stay as trained): graph.*, candidates "
                                               "(candidates=null removes it), sampler.*, failures.delta_z, "
                                               "failures.max_failures, selector.mode, eval.*; a key the experts "
                                               "were trained under is refused.")
    evaluate.add_argument("run", metavar="RUN", help="run folder written by 'ccdp train'")
    evaluate.add_argument("--episodes", metavar="N", help="number of scenarios (default: the recipe's eval.episodes)")
    evaluate.add_argument("--seed", default="0", metavar="S", help="seed of the scenarios (default 0)")
    evaluate.add_argument("--out", required=True, metavar="FILE.json", help="results JSON (not one of RUN's own files)")
    evaluate.add_argument("--batch-size", metavar="B", help="scenes stepped at once (default: recipe)")
    evaluate.add_argument("--split", default="test", metavar="test|val",
                          help="scenario stream: test (default, for reported numbers) or val (for tuning)")
    evaluate.add_argument("--overwrite", action="store_true", help="replace an existing FILE.json (and --video file)")
    evaluate.add_argument("--video", metavar="FILE.mp4",
                          help="also record the first evaluated episode as an MP4 (needs the [viz] extra)")
    evaluate.add_argument("--set", dest="set", action="append", default=[], metavar="KEY=VALUE",
                          help="evaluate under a sampling-side recipe value (omegaconf dotlist, e.g. --set "
                               "sampler.steps=10 or --set 'candidates={count: 8, keep: likely, expert: graph}'); "
                               "repeatable; recorded in the results JSON as 'overrides'")
    _add_device(evaluate)
    _add_workers(evaluate)
    evaluate.set_defaults(handler=cli_eval)

    compare = commands.add_parser("compare", help="pair two runs' results JSONs episode by episode",
                                  description="Compare results JSONs A and B of the same scenarios episode by "
                                              "episode: each side's success (Wilson 95 % interval) and mean "
                                              "attempts, then the mean paired difference A - B of the attempts and "
                                              "of the successes with their 95 % intervals. A and B may each be a "
                                              "comma-separated list (e.g. training seeds), pooled in order: the "
                                              "i-th file of A is paired with the i-th of B.")
    compare.add_argument("a", metavar="A.json[,A2.json...]", help="results JSON(s) A (e.g. CCDP)")
    compare.add_argument("b", metavar="B.json[,B2.json...]",
                         help="results JSON(s) B (e.g. DP*), of the same scenarios, as many as A")
    compare.set_defaults(handler=cli_compare)

    run = commands.add_parser("run", help="demos + train + eval in one go",
                              description="Record demonstrations, train the recipe's experts and evaluate them.")
    run.add_argument("recipe", metavar="RECIPE", help="recipe YAML file")
    run.add_argument("--out", required=True, metavar="RUN", help="run folder")
    _add_quick(run)
    run.add_argument("--seed", metavar="S", help="override the recipe's seed")
    run.add_argument("--overwrite", action="store_true", help="replace a run already in RUN, whole")
    _add_set(run)
    _add_device(run)
    _add_workers(run)
    run.set_defaults(handler=cli_run)

    reproduce = commands.add_parser("reproduce", help="the paper's experiments: table and figures",
                                    description="Run every task x method of the paper and write results.csv, "
                                                "results.md and the figures into DIR.")
    reproduce.add_argument("--out", required=True, metavar="DIR", help="output folder")
    _add_quick(reproduce)
    reproduce.add_argument("--tasks", metavar="a,b",
                           help="tasks to run (default: the paper's five; reach2d only when named)")
    reproduce.add_argument("--methods", metavar="dp,dp_star,ccdp",
                           help="methods to run: recipe names in recipes/<task>/, e.g. ccdp_paper, ccdp_set "
                                "(default: dp, dp_candidates, dp_bid, dp_star, dp_star_candidates, ccdp, those "
                                "the task has; the _candidates ones draw CCDP's K candidate chunks per attempt, "
                                "dp_bid keeps the most coherent of K)")
    reproduce.add_argument("--seed", default="0", metavar="S", help="seed (default 0)")
    reproduce.add_argument("--train-seeds", metavar="0,1,2", help="training seeds: mean ± std over them")
    reproduce.add_argument("--overwrite", action="store_true",
                           help="redo the selected runs from scratch (default: continue, keeping what is finished)")
    reproduce.add_argument("--videos", action="store_true",
                           help="also record DIR/videos/<task>_<method>.mp4: the first test episode, and its middle frame "
                                "as <task>_<method>.png (the [viz] extra)")
    reproduce.add_argument("--report-only", action="store_true",
                           help="only redraw results.md, results.csv and the figures from DIR's results JSON files")
    reproduce.add_argument("--recipes", metavar="DIR", help="recipes folder (default: the repository's recipes/)")
    reproduce.add_argument("--jobs", default="auto", metavar="J",
                           help="runs go to J processes at once, in chains that share no training (a CCDP run with the DP "
                                "run whose state expert it reuses), torch's threads shared out among them; results "
                                "equal --jobs 1 at the same threads per process (default auto: one per CPU core)")
    _add_device(reproduce)
    _add_workers(reproduce)
    reproduce.set_defaults(handler=cli_reproduce)

    tune = commands.add_parser("tune", help="search a trained run's sampling side on the val split (Optuna)",
                               description="Search the sampling side of a trained run with Optuna's TPE sampler, "
                                           "nothing retrained: graph weights (after_failure ones included), "
                                           "failures.delta_z, candidates, sampler and steps, correctors. Each trial "
                                           "evaluates the first N val scenarios (the same ones for every trial); "
                                           "the median pruner stops a trial after a batch of them. The space comes "
                                           "from --space FILE, else the recipe's 'tune:' section, else a default "
                                           "around the hand-set CCDP weights. Writes OUT/trials.csv, best.json, "
                                           "tuned.yaml (the tuned recipe as a delta of the original) and "
                                           "importance.png; a second call with the same OUT resumes the study.")
    tune.add_argument("run", metavar="RUN", help="run folder written by 'ccdp train'")
    tune.add_argument("--out", required=True, metavar="DIR",
                      help="study folder (new, or one a previous ccdp tune of this run wrote: then it resumes)")
    tune.add_argument("--trials", default="40", metavar="N",
                      help="trials to finish, complete or pruned (default 40; the first is the hand-set recipe)")
    tune.add_argument("--episodes", default="100", metavar="N", help="val scenarios per trial (default 100)")
    tune.add_argument("--split", default="val", metavar="val",
                      help="scenario stream the trials are evaluated on: val, the only one accepted")
    tune.add_argument("--space", metavar="FILE",
                      help="search space YAML: override keys to {float: [lo, hi], log: true}, {int: [lo, hi]} or "
                           "{choice: [...]} (default: the recipe's tune: section, else the default space)")
    tune.add_argument("--rungs", default="4", metavar="K",
                      help="batches a trial's episodes are evaluated in; the pruner may stop it after each (default 4)")
    tune.add_argument("--seed", default="0", metavar="S",
                      help="seed of the val scenarios and of the TPE sampler (default 0)")
    _add_workers(tune)
    tune.set_defaults(handler=cli_tune)

    recipe = commands.add_parser("recipe", help="recipe tools ('ccdp recipe check RECIPE')",
                                 description="Recipe tools.")
    recipe_commands = recipe.add_subparsers(dest="recipe_command", metavar="COMMAND", required=True)
    check = recipe_commands.add_parser("check", help="validate a recipe and print its graph as a formula",
                                       description="Validate RECIPE and print the task, the horizon, the experts "
                                                   "and the graph as a formula. Exit 0 if it is valid, 2 otherwise.")
    check.add_argument("recipe", metavar="RECIPE", help="recipe YAML file")
    _add_set(check)
    _add_quick(check)
    check.add_argument("--resolved", action="store_true",
                       help="print the recipe as a run stores it instead: its extends bases, the quick section "
                            "(--quick) and --set merged in, every default filled (YAML)")
    check.set_defaults(handler=cli_recipe_check)

    tasks = commands.add_parser("tasks", help="list the registered tasks and expert types",
                                description="List the registered tasks (action dim, attempt budget, key features) "
                                            "and expert types.")
    tasks.set_defaults(handler=cli_tasks)

    render = commands.add_parser("render", help="save a PNG picture of a task's scene",
                                 description="Render one seeded scenario of a task headless (MUJOCO_GL=egl) "
                                             "to a PNG file, at reset or after one demonstrator chunk.")
    render.add_argument("task", metavar="TASK", help="a registered task (see 'ccdp tasks')")
    render.add_argument("--out", required=True, metavar="FILE.png", help="output picture")
    render.add_argument("--seed", default="0", metavar="S", help="scenario seed (default 0)")
    render.add_argument("--overwrite", action="store_true", help="replace an existing FILE.png")
    render.add_argument("--after-demo", action="store_true",
                        help="render after the scripted demonstrator executed one chunk")
    render.set_defaults(handler=cli_render)

    plot_train = commands.add_parser("plot-train", help="draw a run's training curves into a PNG",
                                     description="Draw RUN/train_log.csv: train and validation loss per expert and "
                                                 "phase, and the validation loss per noise-level bucket.")
    plot_train.add_argument("run", metavar="RUN", help="run folder written by 'ccdp train'")
    plot_train.add_argument("--out", metavar="FILE.png",
                            help="picture: .png, .pdf or .svg (default RUN/train_curves.png, redrawn in place)")
    plot_train.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    plot_train.set_defaults(handler=cli_plot_train)
    return parser


def _resolve(handler):
    """A handler is a function, or 'module:function' imported on use."""
    if callable(handler):
        return handler
    module, _, function = handler.partition(":")
    return getattr(importlib.import_module(module), function)


# ---------------------------------------------------------------------- main
def _one_line(message: str) -> str:
    return " ".join(part.strip() for part in str(message).splitlines() if part.strip())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ccdp`` command; return its exit status."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["demos"] and argv[1:2] in (["export"], ["import"]):
        argv = [f"demos-{argv[1]}", *argv[2:]]
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help (0) or a usage error (2)
        return exit_.code if isinstance(exit_.code, int) else EXIT_BAD_INPUT
    if getattr(args, "handler", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    for stream in (sys.stdout, sys.stderr):  # formulas use ε, Σ, ·
        if hasattr(stream, "reconfigure") and (stream.encoding or "").lower() not in ("utf-8", "utf8"):
            stream.reconfigure(errors="backslashreplace")
    with warnings.catch_warnings():
        # torchrl's import-time deprecation notices are not ours; keep stderr for our one-line errors
        warnings.filterwarnings("ignore", module=r"torchrl(\.|$)")
        try:
            status = _resolve(args.handler)(args)
        except CCDPError as error:
            print(f"error: {_one_line(error)}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
    return 0 if status is None else int(status)


if __name__ == "__main__":
    raise SystemExit(main())
