"""The ``ccdp`` command line (DESIGN.md §4).

Bad input (a :class:`~ccdp.errors.CCDPError`) is reported as one line,
``error: <message>``, on stderr with exit status 2; argparse usage errors exit
2 too, Ctrl-C exits 130. Any other exception is a bug and keeps its traceback.

The handlers are the command-line glue only: they check every flag (numbers as strictly as recipe
numbers, :mod:`ccdp.config.checks`) and every target on disk *before the first write*, then call the
library (``record_demos``/``save_demos``, ``train_run``, ``evaluate``, ``run_recipe``, ``reproduce``), which
knows nothing of argparse. Heavy modules are imported inside the handlers so that ``ccdp --help`` stays fast.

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
from pathlib import Path

from ccdp.devices import device_kwargs, resolve_device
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
                                               "results JSON.")
    evaluate.add_argument("run", metavar="RUN", help="run folder written by 'ccdp train'")
    evaluate.add_argument("--episodes", required=True, metavar="N", help="number of scenarios")
    evaluate.add_argument("--seed", default="0", metavar="S", help="seed of the scenarios (default 0)")
    evaluate.add_argument("--out", required=True, metavar="FILE.json", help="results JSON (not one of RUN's own files)")
    evaluate.add_argument("--batch-size", metavar="B", help="scenes stepped at once (default: recipe)")
    evaluate.add_argument("--split", default="test", metavar="test|val",
                          help="scenario stream: test (default, for reported numbers) or val (for tuning)")
    evaluate.add_argument("--overwrite", action="store_true", help="replace an existing FILE.json (and --video file)")
    evaluate.add_argument("--video", metavar="FILE.mp4",
                          help="also record the first evaluated episode as an MP4 (needs the [viz] extra)")
    _add_device(evaluate)
    _add_workers(evaluate)
    evaluate.set_defaults(handler=cli_eval)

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
    reproduce.add_argument("--methods", default="dp,dp_star,ccdp", metavar="dp,dp_star,ccdp",
                           help="methods to run: recipe names in recipes/<task>/, e.g. ccdp_paper, ccdp_set "
                                "(default: dp,dp_star,ccdp)")
    reproduce.add_argument("--seed", default="0", metavar="S", help="seed (default 0)")
    reproduce.add_argument("--train-seeds", metavar="0,1,2", help="training seeds: mean ± std over them")
    reproduce.add_argument("--overwrite", action="store_true",
                           help="redo the selected runs from scratch (default: continue, keeping what is finished)")
    reproduce.add_argument("--videos", action="store_true",
                           help="also record DIR/videos/<task>_<method>.mp4: the first test episode (the [viz] extra)")
    reproduce.add_argument("--report-only", action="store_true",
                           help="only redraw results.md, results.csv and the figures from DIR's results JSON files")
    reproduce.add_argument("--recipes", metavar="DIR", help="recipes folder (default: the repository's recipes/)")
    _add_device(reproduce)
    _add_workers(reproduce)
    reproduce.set_defaults(handler=cli_reproduce)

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
    render.add_argument("--seed", default="0", metavar="S", help="scenario seed (default 0)")
    render.add_argument("--after-demo", action="store_true",
                        help="render after the scripted demonstrator executed one chunk")
    render.set_defaults(handler=cli_render)

    plot_train = commands.add_parser("plot-train", help="draw a run's training curves into a PNG",
                                     description="Draw RUN/train_log.csv: train and validation loss per expert and "
                                                 "phase, and the validation loss per noise-level bucket.")
    plot_train.add_argument("run", metavar="RUN", help="run folder written by 'ccdp train'")
    plot_train.add_argument("--out", metavar="FILE.png", help="picture (default RUN/train_curves.png)")
    plot_train.set_defaults(handler=cli_plot_train)
    return parser


def _comma_list(value: str | None, flag: str) -> list[str] | None:
    if value is None:
        return None
    items = [item.strip() for item in value.split(",")]
    if not items or any(not item for item in items):
        raise CCDPError(f"{flag}: must be a comma-separated list of names, got {value!r}")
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


# ------------------------------------------------------------------- targets on disk
def _is_run(path: Path) -> bool:
    return (path / "recipe.yaml").is_file() and ((path / "experts").is_dir() or (path / "TRAINED").exists())


def _check_not_run_own(path: Path, flag: str) -> None:
    """Refuse ``path`` if it is one of a run's own files (or under one): RUN/results.json or a new file is fine."""
    from ccdp.run import RUN_OWN

    resolved = path.resolve()
    for parent in resolved.parents:
        if _is_run(parent):
            entry = resolved.relative_to(parent).parts[0]
            if entry in RUN_OWN:
                raise CCDPError(f"{flag} {path}: is the run {parent}'s own {entry!r}; write elsewhere "
                                "(its results.json or a new file)")
            return


def _check_target(path: Path, flag: str, overwrite: bool, *, what: str, allow: Sequence[str] = ()) -> bool:
    """Refuse writing to ``path`` before anything is written: a run's own file, or an existing target without
    ``--overwrite``. Returns whether ``path`` holds something (a non-empty folder or a file). ``allow``: entries
    a folder may hold and still count as empty (a run folder holding only ``demos/``)."""
    _check_not_run_own(path, flag)
    if not path.exists():
        return False
    if path.is_dir():
        entries = [p.name for p in path.iterdir()]
        if not entries or set(entries) <= set(allow):
            return False
    if not overwrite:
        raise CCDPError(f"{flag} {path}: already holds {what}; pass --overwrite to replace it (or choose another {flag})")
    return True


def _int(value, flag: str, minimum: int | None = None) -> int | None:
    from ccdp.config.checks import cli_int

    return None if value is None else cli_int(value, flag, minimum)


# ------------------------------------------------------------------ commands (glue over the library)
def cli_demos(args: argparse.Namespace) -> int:
    from ccdp.data import record_demos, save_demos

    if (args.task is None) == (args.recipe is None):
        raise CCDPError("demos: give a TASK or --recipe RECIPE (one of the two)")
    episodes, seed = _int(args.episodes, "--episodes", 1), _int(args.seed, "--seed", 0)
    if args.task is None:
        from ccdp.recipe import load_recipe

        recipe = load_recipe(args.recipe, overrides=args.set, quick=args.quick)
        task, horizon = recipe.task, recipe.horizon.as_dict()
        episodes = int(recipe.demos["episodes"]) if episodes is None else episodes
        seed = recipe.seed if seed is None else seed
    else:
        from ccdp.tasks import registered_tasks

        if args.set or args.quick:
            raise CCDPError("--set/--quick: only with --recipe")
        if args.task not in registered_tasks():
            raise CCDPError(f"unknown task '{args.task}' (registered: {', '.join(registered_tasks())})")
        if episodes is None:
            raise CCDPError("--episodes: is required with TASK")
        task, horizon, seed = args.task, {}, 0 if seed is None else seed
    out = Path(args.out)
    if out.resolve().is_dir() and _is_run(out.resolve()):
        raise CCDPError(f"--out {out}: is a trained run, not a dataset folder")
    _check_target(out, "--out", args.overwrite, what="a dataset")
    data, meta = record_demos(task, episodes, seed, **horizon)
    save_demos(data, meta, out)
    print(f"{meta['episodes']} demonstrations of {task} ({meta['rows']} decisions) -> {out}")
    return 0


def _recipe_demos(recipe, progress: bool = True):
    from ccdp.data import record_demos

    h = recipe.horizon
    return record_demos(recipe.task, int(recipe.demos["episodes"]), recipe.seed, history=h.history,
                        predict=h.predict, execute=h.execute, progress=progress)


def cli_train(args: argparse.Namespace) -> int:
    from ccdp import distributed

    if args.resume and args.overwrite:
        raise CCDPError("--resume and --overwrite: give one of the two")
    device = distributed.setup(resolve_device(args.device))  # under torchrun: join the process group (DDP)
    try:
        return _train(args, device)
    finally:
        distributed.shutdown()


def _train(args: argparse.Namespace, device) -> int:
    from ccdp import distributed
    from ccdp.data import load_demos, save_demos
    from ccdp.recipe import load_recipe
    from ccdp.training import build_networks, plan_training, replace_whole, train_run, typed_experts
    from ccdp.training_log import make_logger

    main_rank = distributed.is_main()  # only rank 0 writes (and talks)
    recipe = load_recipe(args.recipe, overrides=args.set, quick=args.quick)
    make_logger(args.logger, Path(args.out), check_only=True)
    run = Path(args.out)
    own_demos = args.demos is None
    holds = _check_target(run, "--out", args.overwrite or args.resume, what="a run (pass --resume to continue it)",
                          allow=("demos",))
    recorded = own_demos and not (run / "demos").exists()
    if recorded:  # RUN/demos, recorded from the recipe (as `ccdp run` does); written with the run
        demos, meta = _recipe_demos(recipe, progress=main_rank)
    else:
        demos, meta = load_demos(run / "demos" if own_demos else Path(args.demos), horizon=recipe.horizon.as_dict(),
                                 task=recipe.task)
    if args.resume:
        plan_training(recipe, run, demos, resume=True, experts=build_networks(recipe))  # refuses before any write
    distributed.barrier()  # every process has checked RUN before rank 0 writes it

    def build(target: Path) -> None:
        if own_demos and (recorded or target != run) and main_rank:
            save_demos(demos, meta, target / "demos")
        train_run(recipe, target, demos, resume=args.resume, demos_meta=meta, logger=args.logger,
                  **device_kwargs(device))

    if holds and args.overwrite and main_rank:
        replace_whole(run, build)
    else:
        build(run)
    if main_rank:
        print(f"trained {len(typed_experts(recipe))} network(s) -> {run}")
    return 0


def cli_eval(args: argparse.Namespace) -> int:
    from ccdp.evaluation import evaluate, summary_line
    from ccdp.run import load_run
    from ccdp.training import write_json

    episodes, seed = _int(args.episodes, "--episodes", 1), _int(args.seed, "--seed", 0)
    batch_size = _int(args.batch_size, "--batch-size", 1)
    workers, device = _int(args.workers, "--workers", 1), resolve_device(args.device)
    if args.split not in ("test", "val"):
        raise CCDPError(f"--split: must be test or val, got {args.split!r}")
    out = Path(args.out)
    if out.is_dir():
        raise CCDPError(f"--out {out}: is a folder; give a FILE.json")
    _check_target(out, "--out", args.overwrite, what="a file")
    video = Path(args.video) if args.video else None
    if video is not None:
        if video.suffix.lower() != ".mp4":
            raise CCDPError(f"--video {video}: must name a FILE.mp4")
        _check_target(video, "--video", args.overwrite, what="a file")
    run = load_run(args.run)
    result = evaluate(run, episodes, seed, batch_size=batch_size, split=args.split, device=device, workers=workers)
    write_json(result, out)
    print(summary_line(result))
    print(f"-> {out}")
    if video is not None:
        from ccdp.video import record_episode

        print(f"-> {record_episode(run, video, split=args.split, seed=seed, overwrite=args.overwrite)}")
    return 0


def cli_run(args: argparse.Namespace) -> int:
    from ccdp import distributed
    from ccdp.evaluation import run_recipe, summary_line
    from ccdp.recipe import load_recipe

    if distributed.launched():
        raise CCDPError("ccdp run: not under torchrun; train with `torchrun ... -m ccdp train`, then `ccdp eval`")
    seed = _int(args.seed, "--seed", 0)
    workers, device = _int(args.workers, "--workers", 1), resolve_device(args.device)
    overrides = list(args.set) + ([f"seed={seed}"] if seed is not None else [])
    recipe = load_recipe(args.recipe, overrides=overrides, quick=args.quick)
    out = Path(args.out)
    _check_target(out, "--out", args.overwrite, what="a run")
    result = run_recipe(recipe, out, overwrite=args.overwrite, device=device, workers=workers)
    print(summary_line(result))
    print(f"-> {out / 'results.json'}")
    return 0


def cli_plot_train(args: argparse.Namespace) -> int:
    from ccdp.plot_train import plot_training

    out = Path(args.out) if args.out else None
    if out is not None:
        _check_not_run_own(out, "--out")
    print(f"-> {plot_training(args.run, out)}")
    return 0


def cli_render(args: argparse.Namespace) -> int:
    from ccdp.tasks.render import cli_render as render

    args.seed = _int(args.seed, "--seed", 0)
    _check_not_run_own(Path(args.out), "--out")
    return render(args)


def cli_reproduce(args: argparse.Namespace) -> int:
    from ccdp.config.checks import cli_int_list
    from ccdp.reproduce import reproduce

    if args.report_only:
        from ccdp.report import load_results, write_report

        results = load_results(args.out)
        if not results:
            raise CCDPError(f"--out {args.out}: holds no results (no {args.out}/<task>/<method>/seed<k>/results.json)")
        write_report(results, args.out)
        print(f"-> {Path(args.out) / 'results.md'}")
        return 0
    seed = _int(args.seed, "--seed", 0)
    options = {"device": resolve_device(args.device), "workers": _int(args.workers, "--workers", 1),
               "videos": args.videos}
    if args.train_seeds is not None:
        options["train_seeds"] = cli_int_list(args.train_seeds, "--train-seeds", minimum=0)
    tasks, methods = _comma_list(args.tasks, "--tasks"), _comma_list(args.methods, "--methods")
    _check_not_run_own(Path(args.out), "--out")
    reproduce(args.out, tasks=tasks, methods=methods, quick=args.quick, seed=seed, recipes=args.recipes,
              overwrite=args.overwrite, **options)
    print(f"-> {Path(args.out) / 'results.md'}")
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
