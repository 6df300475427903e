"""Runs spread over processes: the planned runs split into chains that share no training, the chains run
largest training first, torch's threads shared out among the processes."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable
from pathlib import Path

from ccdp.experts.set_recovery import DEFAULT_SET_HIDDEN
from ccdp.reproduce.jobs import Job


def default_jobs() -> int:
    """Task processes at once by default: one per CPU core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def chains(jobs: list[Job]) -> list[list[Job]]:
    """``jobs`` split into chains that share nothing but their demonstrations, each chain in the order of ``jobs``,
    the chains in the order of their first run.

    Two runs are in one chain when a network of one could be a network of the other: the recipe's share of
    their training records (:attr:`ccdp.config.plan.NetworkPlan.record`: spec, training settings, seeds,
    schedule, synthesis) and those of the networks it depends on are equal, on the same demonstrations. The
    expert cache of the process that runs a chain then trains such a network once, as in one process; runs of
    different chains train nothing alike, so they may run side by side."""
    parent = list(range(len(jobs)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[str, int] = {}
    for i, job in enumerate(jobs):
        for key in network_keys(job).values():
            j = owner.setdefault(key, i)
            parent[root(i)] = root(j)
    grouped: dict[int, list[Job]] = {}
    for i, job in enumerate(jobs):
        grouped.setdefault(root(i), []).append(job)
    return list(grouped.values())


def network_keys(job: Job) -> dict[str, str]:
    """Each network of a run -> :func:`ccdp.reproduce.cache.network_hashes` of its demonstrations' folder name and
    the recipe's share of its training record: networks of equal keys are the candidates for the expert cache."""
    from ccdp.reproduce.cache import network_hashes
    from ccdp.reproduce.jobs import demos_dir

    plan = job.recipe.plan
    demos = demos_dir(Path(), job.recipe).as_posix()  # the task and the request, not where OUT is
    return network_hashes(plan, {name: {"demos": demos, "record": net.record} for name, net in plan.networks.items()})


def chain_work(chain: list[Job]) -> float:
    """:func:`training_work` of a chain, each network its runs share counted once."""
    seen, work = set(), 0.0
    for job in chain:
        for name, key in network_keys(job).items():
            if key not in seen:
                seen.add(key)
                work += network_work(job, name)
    return work


def training_work(job: Job) -> float:
    """A rough size of a run's training, to start the largest chains first: Σ over its networks of optimizer
    steps × batch size × Σ_l hidden_l · hidden_{l+1} (the hidden layers' multiply-adds), plus, for a
    ``set_mlp`` or ``set_unet`` expert, its φ's two set_hidden² layers on the (set_size + 1) / 2 slots a synthesized set fills
    on average (quick BP: 3× its trunk), and for a ``unet`` (or ``set_unet``'s trunk) its convolutions (:func:`_unet_width`). Evaluation and synthesis are left out, so it only orders chains whose
    trainings differ a lot."""
    return sum(network_work(job, name) for name in job.recipe.plan.networks)


def network_work(job: Job, name: str) -> float:
    """One network's share of :func:`training_work`."""
    plan = job.recipe.plan
    net = plan.networks[name]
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
    return float(steps) * batch * width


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


def run_in_processes(stages: list[tuple[Callable, list, list[float]]], jobs: int, options: dict) -> list[list]:
    """Each stage ``(run, groups, sizes)`` after the one before: ``run(group, progress=False, **options)`` for
    each group, in a pool of ``jobs`` processes (spawned: no forked torch or MuJoCo state) shared by the stages.

    A stage's groups are submitted largest ``size`` first, so that a long one does not start last and run
    alone; each stage's results keep its groups' order. A Ctrl-C (or a failed group) stops the other
    processes as a Ctrl-C in each would (:func:`_stop`); a process whose parent dies is killed with it
    (:func:`_task_process`), so nothing keeps writing into OUT after the command is gone."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    threads = max(1, torch_threads() // jobs)
    done = []
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_task_process, initargs=(threads,))
    try:
        for run, groups, sizes in stages:
            by_size = sorted(range(len(groups)), key=lambda g: -sizes[g])
            futures = {g: pool.submit(run, groups[g], progress=False, **options) for g in by_size}
            done.append([futures[g].result() for g in range(len(groups))])
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown()
    return done


#: seconds a task process has to finish its optimizer step and write its in-progress checkpoint after a Ctrl-C
STOP_GRACE_S = 60.0


def _stop(pool) -> None:
    """Cancel what has not started, send each task process the SIGINT a terminal's Ctrl-C would (training stops at
    the end of its optimizer step and keeps an in-progress checkpoint), then kill the ones still running after
    :data:`STOP_GRACE_S`."""
    import multiprocessing
    import signal
    import time

    pool.shutdown(wait=False, cancel_futures=True)
    children = multiprocessing.active_children()
    for child in children:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child.pid, signal.SIGINT)
    deadline = time.monotonic() + STOP_GRACE_S  # one grace period for all of them, not one each
    for child in children:
        child.join(max(0.0, deadline - time.monotonic()))
        if child.is_alive():
            child.kill()


def torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def _task_process(threads: int) -> None:
    import torch

    if sys.platform.startswith("linux"):  # killed with the command (PR_SET_PDEATHSIG), not left writing into OUT
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)

    os.environ["OMP_NUM_THREADS"] = str(threads)  # evaluation worker processes (--workers) inherit it
    torch.set_num_threads(threads)
