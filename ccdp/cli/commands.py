"""The ``ccdp`` commands' handlers: the command-line glue between the parsed flags and the library.

Each ``cli_*`` checks every flag (numbers as strictly as recipe numbers, :mod:`ccdp.config.checks`) and
every target on disk *before the first write*, then calls the library (``record_demos``/``save_demos``,
``train_run``, ``evaluate``, ``compare_results``, ``run_recipe``, ``reproduce``), which knows nothing of
argparse. Heavy modules are imported inside the handlers so that ``ccdp --help`` stays fast. The parser and
``main`` are in :mod:`ccdp.cli.parser`.
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from ccdp.cli.targets import check_distinct, check_file, check_folder
from ccdp.errors import CCDPError
from ccdp.util.devices import device_kwargs, resolve_device
from ccdp.util.locks import exclusive


def _comma_list(value: str | None, flag: str) -> list[str] | None:
    if value is None:
        return None
    items = [item.strip() for item in value.split(",")]
    if not items or any(not item for item in items):
        raise CCDPError(f"{flag}: must be a comma-separated list of names, got {value!r}")
    repeated = sorted({item for item in items if items.count(item) > 1})
    if repeated:
        raise CCDPError(f"{flag}: {repeated[0]!r} is given twice (each run would count twice); name each once")
    return items


# ------------------------------------------------------------------ commands
def cli_recipe_check(args: argparse.Namespace) -> int:
    from ccdp.config.load import load_recipe

    recipe = load_recipe(args.recipe, overrides=args.set, quick=args.quick)
    if args.resolved:  # the recipe a run of it saves as RUN/recipe.yaml
        print(recipe.to_yaml(), end="")
        return 0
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
        if spec.get("parameterization", "eps") != "eps":
            kind += f" ({spec['parameterization']})"
        print(f"  {expert:<{width}}  {kind}  conditions=[{conditions}]")
    print(f"graph    {recipe.formula()}")
    spec = recipe.candidates
    if spec is not None:
        keep = {"first": "the first", "likely": f"the most likely under {spec.get('expert')}",
                "farthest": "the farthest from the failures"}[spec["keep"]]
        scenes = "every scene" if spec["when"] == "always" else "a scene with a recorded failure"
        dropped = f", those within δ_z of a failure ({recipe.failures['feature']}) dropped" if spec["reject"] else ""
        print(f"chunks   {spec['count']} candidates for {scenes}{dropped}; {keep} kept")
    print("ok")
    return 0


def cli_tasks(args: argparse.Namespace) -> int:
    from ccdp.experts import registered_experts
    from ccdp.tasks import registered_tasks, task_info
    from ccdp.tasks.registry import OPTIONAL_TASKS

    print("tasks")
    names = sorted(set(registered_tasks()) | set(OPTIONAL_TASKS))
    width = max((len(task) for task in names), default=0)
    for task in names:
        try:
            info = task_info(task)
        except CCDPError:  # an optional task whose extra is not installed
            print(f"  {task:<{width}}  needs {OPTIONAL_TASKS[task][1]}")
            continue
        features = ", ".join(f"{feature}[{dim}]" for feature, dim in info.key_features.items())
        print(f"  {task:<{width}}  action dim {info.action_dim}  budget {info.default_budget}  "
              f"key features: {features}")
    print("expert types")
    for kind in registered_experts():
        print(f"  {kind}")
    return 0


# ------------------------------------------------------------------- targets on disk (ccdp.cli.targets)
def _inputs(paths: dict) -> dict[str, Path]:
    """A command's inputs by what they are (``the recipe``, ``--demos``), for the checks of its outputs."""
    return {name: Path(path) for name, path in paths.items() if path}


def _int(value, flag: str, minimum: int | None = None, maximum: int | None = None) -> int | None:
    from ccdp.config.checks import cli_int

    return None if value is None else cli_int(value, flag, minimum, maximum)


def _seed(value, flag: str = "--seed") -> int | None:
    """A seed flag, bounded as a recipe's seed is (0 <= s < 2**63)."""
    from ccdp.config.checks import SEED_LIMIT

    return _int(value, flag, 0, SEED_LIMIT - 1)


# ------------------------------------------------------------------ commands (glue over the library)
def cli_demos(args: argparse.Namespace) -> int:
    from ccdp.demos.dataset import record_demos, save_demos

    if (args.task is None) == (args.recipe is None):
        raise CCDPError("demos: give a TASK or --recipe RECIPE (one of the two)")
    episodes, seed = _int(args.episodes, "--episodes", 1), _seed(args.seed)
    if args.task is None:
        from ccdp.config.load import load_recipe

        recipe = load_recipe(args.recipe, overrides=args.set, quick=args.quick)
        task, horizon = recipe.task, recipe.horizon.as_dict()
        episodes = int(recipe.demos["episodes"]) if episodes is None else episodes
        seed = recipe.seed if seed is None else seed
    else:
        from ccdp.tasks import task_class

        if args.set or args.quick:
            raise CCDPError("--set/--quick: only with --recipe")
        task_class(args.task)  # an unknown task, or an optional one whose extra is missing, is refused here
        if episodes is None:
            raise CCDPError("--episodes: is required with TASK")
        task, horizon, seed = args.task, {}, 0 if seed is None else seed
    out = Path(args.out)
    check = dict(flag="--out", kind="dataset", overwrite=args.overwrite, inputs=_inputs({"the recipe": args.recipe}))
    check_folder(out, **check)
    with exclusive(out):
        check_folder(out, **check)  # again, now that no other command writes it
        data, meta = record_demos(task, episodes, seed, **horizon)
        save_demos(data, meta, out.resolve())
    print(f"{meta['episodes']} demonstrations of {task} ({meta['rows']} decisions) -> {out}")
    return 0


def cli_demos_export(args: argparse.Namespace) -> int:
    from ccdp.demos.dataset import load_demos
    from ccdp.demos.minari_io import export_minari

    data, meta = load_demos(args.demos)
    out = Path(args.out)
    check = dict(flag="--out", kind="dataset", overwrite=args.overwrite, inputs=_inputs({"DEMOS": args.demos}))
    check_folder(out, **check)
    with exclusive(out):
        check_folder(out, **check)
        export_minari(data, meta, out.resolve())
    print(f"{len(set(data['episode'].tolist()))} demonstrations of {meta['task']} ({meta['rows']} decisions) "
          f"-> {out} (Minari)")
    return 0


def cli_demos_import(args: argparse.Namespace) -> int:
    from ccdp.demos.dataset import save_demos
    from ccdp.demos.minari_io import import_minari
    from ccdp.tasks import task_class

    task_class(args.task)  # an unknown task, or one whose extra is missing, is refused before anything is read
    out = Path(args.out)
    check = dict(flag="--out", kind="dataset", overwrite=args.overwrite, inputs=_inputs({"DIR": args.source}))
    check_folder(out, **check)
    data, meta = import_minari(args.source, args.task)
    with exclusive(out):
        check_folder(out, **check)
        save_demos(data, meta, out.resolve())
    print(f"{meta['episodes']} demonstrations of {args.task} ({meta['rows']} decisions) -> {out}")
    return 0


def _recipe_demos(recipe, progress: bool = True):
    from ccdp.demos.dataset import record_requested

    return record_requested(recipe.plan.demos, progress=progress)


def cli_train(args: argparse.Namespace) -> int:
    from ccdp.train import distributed

    if args.resume and args.overwrite:
        raise CCDPError("--resume and --overwrite: give one of the two")
    device = distributed.setup(resolve_device(args.device))  # under torchrun: join the process group (DDP)
    try:
        return _train(args, device)
    finally:
        distributed.shutdown()


def _train(args: argparse.Namespace, device) -> int:
    from ccdp.train import distributed
    from ccdp.config.load import load_recipe
    from ccdp.runs.directory import check_resume
    from ccdp.train.log import make_logger

    main_rank = distributed.is_main()  # only rank 0 writes (and talks)
    recipe = load_recipe(args.recipe, overrides=args.set, quick=args.quick)
    make_logger(args.logger, Path(args.out), check_only=True)
    own_demos = args.demos is None
    check = dict(flag="--out", kind="run", overwrite=args.overwrite, resume=args.resume, allow=("demos",),
                 inputs=_inputs({"the recipe": args.recipe, "--demos": args.demos}), hint=", or --resume to continue it")
    check_folder(args.out, **check)
    run = Path(args.out).resolve()
    with exclusive(run) if main_rank else contextlib.nullcontext():
        holds = check_folder(args.out, **check)  # again, now that no other command writes it
        if args.resume:
            check_resume(run, recipe, own_demos=own_demos)
        return _train_locked(args, device, recipe, run, holds, own_demos, main_rank)


def _train_locked(args, device, recipe, run: Path, holds: bool, own_demos: bool, main_rank: bool) -> int:
    from ccdp.train import distributed
    from ccdp.demos.dataset import load_demos, save_demos
    from ccdp.runs.loading import build_networks
    from ccdp.runs.directory import replace_whole
    from ccdp.train.loop import train_run
    from ccdp.train.plan import plan_training

    recorded = own_demos and not (run / "demos").exists()
    if recorded:  # RUN/demos, recorded from the recipe (as `ccdp run` does); written with the run
        demos, meta = _recipe_demos(recipe, progress=main_rank)
    else:
        demos, meta = load_demos(run / "demos" if own_demos else Path(args.demos), horizon=recipe.horizon.as_dict(),
                                 task=recipe.task)
    prepared = None
    if args.resume:  # refuses before any write; the training then follows this plan
        prepared = plan_training(recipe, run, demos, resume=True, experts=build_networks(recipe))
    distributed.barrier()  # every process has checked RUN before rank 0 writes it

    def build(target: Path) -> None:
        if own_demos and (recorded or target != run) and main_rank:
            save_demos(demos, meta, target / "demos")
        train_run(recipe, target, demos, resume=args.resume, demos_meta=meta, logger=args.logger,
                  prepared=prepared if target == run else None, resumable=target == run, **device_kwargs(device))

    if holds and args.overwrite and main_rank:
        try:
            replace_whole(run, build)
        except KeyboardInterrupt:
            print(f"interrupted: {args.out} is as it was (the new run, built beside it, was removed)", flush=True)
            raise
    else:
        build(run)
    if main_rank:
        print(f"trained {len(recipe.networks())} network(s) -> {args.out}")
    return 0


def cli_eval(args: argparse.Namespace) -> int:
    from ccdp.evaluate.rollout import evaluate
    from ccdp.evaluate.metrics import summary_line
    from ccdp.evaluate.settings import check_sampling_overrides, with_sampling_overrides
    from ccdp.runs.loading import load_run
    from ccdp.util.files import write_json

    overrides = list(args.set)
    check_sampling_overrides(overrides)  # a training key is refused before anything is loaded
    episodes, seed = _int(args.episodes, "--episodes", 1), _seed(args.seed)
    batch_size = _int(args.batch_size, "--batch-size", 1)
    workers, device = _int(args.workers, "--workers", 1), resolve_device(args.device)
    if args.split not in ("test", "val"):
        raise CCDPError(f"--split: must be test or val, got {args.split!r}")
    out = Path(args.out)
    check_file(out, "--out", (".json",), overwrite=args.overwrite)
    video = Path(args.video) if args.video else None
    if video is not None:
        check_file(video, "--video", (".mp4",), overwrite=args.overwrite)
    check_distinct({"--out": out, "--video": video})
    run = with_sampling_overrides(load_run(args.run), overrides)
    episodes = int(run.recipe.eval["episodes"]) if episodes is None else episodes
    result = evaluate(run, episodes, seed, batch_size=batch_size, split=args.split, device=device, workers=workers)
    if overrides:
        result["overrides"] = overrides
    write_json(result, out)
    print(summary_line(result) + (f"  --set {' '.join(overrides)}" if overrides else ""))
    print(f"-> {out}")
    if video is not None:
        from ccdp.evaluate.video import record_episode

        print(f"-> {record_episode(run, video, split=args.split, seed=seed, overwrite=args.overwrite)}")
    return 0


def cli_compare(args: argparse.Namespace) -> int:
    from ccdp.evaluate.compare import compare_results, format_comparison

    print(format_comparison(compare_results(args.a.split(","), args.b.split(","))))
    return 0


def cli_run(args: argparse.Namespace) -> int:
    from ccdp.train import distributed
    from ccdp.cli.pipeline import run_recipe
    from ccdp.evaluate.metrics import summary_line
    from ccdp.config.load import load_recipe

    if distributed.launched():
        raise CCDPError("ccdp run: not under torchrun; train with `torchrun ... -m ccdp train`, then `ccdp eval`")
    seed = _seed(args.seed)
    workers, device = _int(args.workers, "--workers", 1), resolve_device(args.device)
    overrides = list(args.set) + ([f"seed={seed}"] if seed is not None else [])
    recipe = load_recipe(args.recipe, overrides=overrides, quick=args.quick)
    out = Path(args.out)
    check = dict(flag="--out", kind="run", overwrite=args.overwrite, inputs=_inputs({"the recipe": args.recipe}))
    check_folder(out, **check)
    with exclusive(out):
        holds = check_folder(out, **check)  # again, now that no other command writes it
        try:
            result = run_recipe(recipe, out.resolve(), overwrite=args.overwrite and holds, device=device,
                                workers=workers)
        except KeyboardInterrupt:
            if args.overwrite and holds:
                print(f"interrupted: {out} is as it was (the new run, built beside it, was removed)", flush=True)
            raise
    print(summary_line(result))
    print(f"-> {out / 'results.json'}")
    return 0


def cli_plot_train(args: argparse.Namespace) -> int:
    from ccdp.train.plot import plot_training

    from ccdp.train.plot import FORMATS

    if args.out is not None:
        check_file(args.out, "--out", FORMATS, overwrite=args.overwrite)
    print(f"-> {plot_training(args.run, args.out)}")
    return 0


def cli_render(args: argparse.Namespace) -> int:
    from ccdp.tasks.render import cli_render as render

    args.seed = _seed(args.seed)
    check_file(args.out, "--out", (".png",), overwrite=args.overwrite)
    return render(args)


def cli_reproduce(args: argparse.Namespace) -> int:
    from ccdp.config.checks import SEED_LIMIT, cli_int_list
    from ccdp.reproduce.scheduler import default_jobs
    from ccdp.reproduce.driver import reproduce
    from ccdp.reproduce.jobs import default_recipes_dir

    if args.report_only:
        from ccdp.reproduce.report import REPORT_OUTPUTS, load_results, write_report

        for name in REPORT_OUTPUTS:  # redrawn: replaced without --overwrite
            check_file(Path(args.out) / name, "--out", (Path(name).suffix,), overwrite=True)
        results = load_results(args.out)
        if not results:
            raise CCDPError(f"--out {args.out}: holds no results (no {args.out}/<task>/<method>/seed<k>/results.json)")
        write_report(results, args.out)
        print(f"-> {Path(args.out) / 'results.md'}")
        return 0
    seed = _seed(args.seed)
    options = {"device": resolve_device(args.device), "workers": _int(args.workers, "--workers", 1),
               "videos": args.videos,
               "jobs": default_jobs() if args.jobs == "auto" else _int(args.jobs, "--jobs", 1)}
    if args.train_seeds is not None:
        options["train_seeds"] = cli_int_list(args.train_seeds, "--train-seeds", minimum=0, maximum=SEED_LIMIT - 1)
    tasks, methods = _comma_list(args.tasks, "--tasks"), _comma_list(args.methods, "--methods")
    check = dict(flag="--out", kind="reproduction", overwrite=args.overwrite, resume=True,
                 inputs=_inputs({"--recipes": args.recipes or default_recipes_dir()}))
    check_folder(args.out, **check)
    with exclusive(args.out):
        check_folder(args.out, **check)  # again, now that no other command writes it
        reproduce(args.out, tasks=tasks, methods=methods, quick=args.quick, seed=seed, recipes=args.recipes,
                  overwrite=args.overwrite, **options)
    print(f"-> {Path(args.out) / 'results.md'}")
    return 0


def cli_tune(args: argparse.Namespace) -> int:
    from ccdp.errors import OutputError
    from ccdp.tune.study import STORAGE_FILE, check_split, tune
    from ccdp.util.files import probe_writable

    trials, episodes = _int(args.trials, "--trials", 1), _int(args.episodes, "--episodes", 1)
    rungs, seed = _int(args.rungs, "--rungs", 1), _seed(args.seed)
    workers = _int(args.workers, "--workers", 1)
    check_split(args.split)  # before anything is written
    run, out = Path(args.run).resolve(), Path(args.out)
    if not (run / "recipe.yaml").is_file():
        raise CCDPError(f"{args.run}: not a ccdp run directory (no recipe.yaml); train one with `ccdp train`")
    if out.resolve() == run or run in out.resolve().parents:
        raise OutputError(f"--out {out}: lies inside the run {args.run}; give a folder of its own")
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"--out {out}: is a file; give a folder (a new one, or one a ccdp tune study holds)")
        if any(out.iterdir()) and not (out / STORAGE_FILE).is_file():
            raise OutputError(f"--out {out}: holds files that ccdp tune did not write; give a new folder")
    else:
        out.mkdir(parents=True)
    probe_writable(out)
    tune(run, out, trials=trials, episodes=episodes, split=args.split, space_file=args.space, rungs=rungs,
         seed=seed, workers=workers)
    return 0
