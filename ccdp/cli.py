"""The ``ccdp`` command line (DESIGN.md §4).

Bad input (a :class:`~ccdp.errors.CCDPError`) is reported as one line,
``error: <message>``, on stderr with exit status 2; argparse usage errors exit
2 too, Ctrl-C exits 130. Any other exception is a bug and keeps its traceback.

Only ``recipe check`` and ``tasks`` live here; the other commands are handlers
``module:function`` imported when they run, so that ``ccdp --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from ccdp.errors import CCDPError

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def _add_set(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a recipe value (omegaconf dotlist, e.g. --set train.epochs=5); repeatable")


def _add_quick(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="merge the recipe's 'quick' section over it (a small, fast variant)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ccdp", description="Compose conditional diffusion policies (CCDP): recipes, training, evaluation.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    demos = commands.add_parser("demos", help="record scripted, successful demonstrations of a task",
                                description="Run the task's scripted demonstrator and save the demonstrations "
                                            "(a TensorDict memmap) to DIR.")
    demos.add_argument("task", metavar="TASK", help="a registered task (see 'ccdp tasks')")
    demos.add_argument("--episodes", type=int, required=True, metavar="N", help="number of demonstrations")
    demos.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the scenarios (default 0)")
    demos.add_argument("--out", required=True, metavar="DIR", help="output folder")
    demos.set_defaults(handler="ccdp.data:cli_demos")

    train = commands.add_parser("train", help="train every expert of a recipe",
                                description="Train every expert the recipe declares (synthesizing recovery data "
                                            "where the recipe asks for it) into the run folder RUN.")
    train.add_argument("recipe", metavar="RECIPE", help="recipe YAML file")
    train.add_argument("--out", required=True, metavar="RUN", help="run folder (checkpoints, logs, resolved recipe)")
    _add_set(train)
    train.add_argument("--resume", action="store_true", help="continue an interrupted run, keeping finished experts")
    _add_quick(train)
    train.add_argument("--demos", metavar="DIR", help="demonstrations to train on (default: recorded into RUN)")
    train.set_defaults(handler="ccdp.training:cli_train")

    evaluate = commands.add_parser("eval", help="seeded evaluation of a trained run",
                                   description="Roll out N seeded scenarios with a trained run and write the "
                                               "results JSON.")
    evaluate.add_argument("run", metavar="RUN", help="run folder written by 'ccdp train'")
    evaluate.add_argument("--episodes", type=int, required=True, metavar="N", help="number of scenarios")
    evaluate.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the scenarios (default 0)")
    evaluate.add_argument("--out", required=True, metavar="FILE.json", help="results JSON")
    evaluate.add_argument("--batch-size", type=int, metavar="B", help="scenes stepped at once (default: recipe)")
    evaluate.set_defaults(handler="ccdp.evaluation:cli_eval")

    run = commands.add_parser("run", help="demos + train + eval in one go",
                              description="Record demonstrations, train the recipe's experts and evaluate them.")
    run.add_argument("recipe", metavar="RECIPE", help="recipe YAML file")
    run.add_argument("--out", required=True, metavar="RUN", help="run folder")
    _add_quick(run)
    run.add_argument("--seed", type=int, metavar="S", help="override the recipe's seed")
    run.add_argument("--overwrite", action="store_true", help="replace a run already trained in RUN")
    _add_set(run)
    run.set_defaults(handler="ccdp.evaluation:cli_run")

    reproduce = commands.add_parser("reproduce", help="the paper's experiments: table and figures",
                                    description="Run every task x method of the paper and write results.csv, "
                                                "results.md and the figures into DIR.")
    reproduce.add_argument("--out", required=True, metavar="DIR", help="output folder")
    _add_quick(reproduce)
    reproduce.add_argument("--tasks", type=_comma_list, metavar="a,b", help="tasks to run (default: all)")
    reproduce.add_argument("--methods", type=_comma_list, default=["dp", "dp_star", "ccdp"], metavar="dp,dp_star,ccdp",
                           help="methods to run (default: dp,dp_star,ccdp)")
    reproduce.add_argument("--seed", type=int, default=0, metavar="S", help="seed (default 0)")
    reproduce.add_argument("--overwrite", action="store_true", help="replace runs already trained under DIR")
    reproduce.add_argument("--recipes", metavar="DIR", help="recipes folder (default: the repository's recipes/)")
    reproduce.set_defaults(handler="ccdp.reproduce:cli_reproduce")

    recipe = commands.add_parser("recipe", help="recipe tools ('ccdp recipe check RECIPE')",
                                 description="Recipe tools.")
    recipe_commands = recipe.add_subparsers(dest="recipe_command", metavar="COMMAND", required=True)
    check = recipe_commands.add_parser("check", help="validate a recipe and print its graph as a formula",
                                       description="Validate RECIPE and print the task, the horizon, the experts "
                                                   "and the graph as a formula. Exit 0 if it is valid, 2 otherwise.")
    check.add_argument("recipe", metavar="RECIPE", help="recipe YAML file")
    _add_set(check)
    _add_quick(check)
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
    render.add_argument("--seed", type=int, default=0, metavar="S", help="scenario seed (default 0)")
    render.add_argument("--after-demo", action="store_true",
                        help="render after the scripted demonstrator executed one chunk")
    render.set_defaults(handler="ccdp.tasks.render:cli_render")
    return parser


def _comma_list(value: str) -> list[str]:
    items = [item.strip() for item in value.split(",") if item.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return items


def _resolve(handler):
    """A handler is a function, or 'module:function' imported on use."""
    if callable(handler):
        return handler
    module, _, function = handler.partition(":")
    return getattr(importlib.import_module(module), function)


# ------------------------------------------------------------------ commands
def cli_recipe_check(args: argparse.Namespace) -> int:
    from ccdp.recipe import load_recipe

    recipe = load_recipe(args.recipe, overrides=args.set, quick=args.quick)
    horizon = recipe.horizon
    shapes = recipe.condition_shapes()
    print(f"recipe   {args.recipe}")
    print(f"method   {recipe.method}")
    print(f"task     {recipe.task}  (action chunk {recipe.action_shape[0]} x {recipe.action_shape[1]})")
    print(f"horizon  history={horizon.history} predict={horizon.predict} execute={horizon.execute}")
    print("experts")
    width = max(len(expert) for expert in recipe.experts)
    for expert, spec in recipe.experts.items():
        conditions = ", ".join(f"{c}[{shapes[c][0]}]" for c in spec["conditions"])
        kind = f"view of {spec['from']}" if recipe.is_view(expert) else spec["type"]
        print(f"  {expert:<{width}}  {kind}  conditions=[{conditions}]")
    print(f"graph    {recipe.formula()}")
    print("ok")
    return 0


def cli_tasks(args: argparse.Namespace) -> int:
    from ccdp.experts import registered_experts
    from ccdp.tasks import registered_tasks, task_info

    print("tasks")
    names = registered_tasks()
    width = max((len(task) for task in names), default=0)
    for task in names:
        info = task_info(task)
        features = ", ".join(f"{feature}[{dim}]" for feature, dim in info.key_features.items())
        print(f"  {task:<{width}}  action dim {info.action_dim}  budget {info.default_budget}  "
              f"key features: {features}")
    print("expert types")
    for kind in registered_experts():
        print(f"  {kind}")
    return 0


# ---------------------------------------------------------------------- main
def _one_line(message: str) -> str:
    return " ".join(part.strip() for part in str(message).splitlines() if part.strip())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ccdp`` command; return its exit status."""
    parser = build_parser()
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
