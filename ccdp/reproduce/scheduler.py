"""Tasks spread over processes, the largest training first, torch's threads shared out among them."""

from __future__ import annotations

import os
from collections.abc import Callable

from ccdp.experts.set_recovery import DEFAULT_SET_HIDDEN
from ccdp.reproduce.jobs import Job


def default_jobs() -> int:
    """Task processes at once by default: one per CPU core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def training_work(job: Job) -> float:
    """A rough size of a run's training, to start the largest tasks first: Σ over its networks of optimizer
    steps × batch size × Σ_l hidden_l · hidden_{l+1} (the hidden layers' multiply-adds), plus, for a
    ``set_mlp`` or ``set_unet`` expert, its φ's two set_hidden² layers on the (set_size + 1) / 2 slots a synthesized set fills
    on average (quick BP: 3× its trunk), and for a ``unet`` (or ``set_unet``'s trunk) its convolutions (:func:`_unet_width`). Evaluation and synthesis are left out, so it only orders tasks whose
    trainings differ a lot."""
    plan, work = job.recipe.plan, 0.0
    for net in plan.networks.values():
        spec, batch = net.spec, int(net.train["batch_size"])
        steps = net.steps(plan.demos.episodes)  # rows ≈ episodes: an order of magnitude is enough here
        if spec.get("type") in ("unet", "set_unet"):
            width = _unet_width(spec, plan.recipe.horizon.predict)
        else:
            hidden = [int(h) for h in spec.get("hidden", [256])]
            width = sum(a * b for a, b in zip(hidden, hidden[1:])) or hidden[0] ** 2
        if spec.get("type") in ("set_mlp", "set_unet"):
            filled = (int((spec.get("data") or {}).get("set_size", 1)) + 1) / 2
            width += filled * 2 * int(spec.get("set_hidden", DEFAULT_SET_HIDDEN)) ** 2
        work += float(steps) * batch * width
    return work


#: a temporal UNet's optimizer step costs about this many times an MLP step of as many multiply-adds on a CPU
#: (object packing, one thread, 1 000 steps of batch 256: UNet [32, 64] kernel 3, 95 s; MLP [256, 512, 1024], 37 s)
UNET_CPU_FACTOR = 3.0


def _unet_width(spec, length: int) -> float:
    """A UNet's multiply-adds per row, as MLP-equivalents: at each level, down and up, two residual blocks of
    two convolutions c² · kernel · (the chunk length at that level), times :data:`UNET_CPU_FACTOR`."""
    dims = [int(c) for c in spec.get("down_dims", (64, 128))]
    kernel = int(spec.get("kernel_size", 5))
    macs = sum(2 * 2 * 2 * c * c * kernel * max(1, length // 2 ** i) for i, c in enumerate(dims))
    return UNET_CPU_FACTOR * macs


def run_in_processes(run_task: Callable, groups: list[list[Job]], jobs: int, options: dict) -> list:
    """``run_task(group, progress=False, **options)`` for each task's runs, in a process of a pool of ``jobs`` (spawned: no forked torch or MuJoCo state).

    The tasks are submitted largest training first (:func:`training_work`), so that a long task does not
    start last and run alone; the results keep the tasks' order."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import torch

    threads = max(1, torch.get_num_threads() // jobs)
    print(f"{len(groups)} tasks in {jobs} processes at once, {threads} torch thread(s) each", flush=True)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_task_process, initargs=(threads,)) as pool:
        by_size = sorted(range(len(groups)), key=lambda g: -sum(training_work(j) for j in groups[g]))
        futures = {g: pool.submit(run_task, groups[g], progress=False, **options) for g in by_size}
        return [futures[g].result() for g in range(len(groups))]


def _task_process(threads: int) -> None:
    import torch

    os.environ["OMP_NUM_THREADS"] = str(threads)  # evaluation worker processes (--workers) inherit it
    torch.set_num_threads(threads)
