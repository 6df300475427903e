"""Fitting one network: ε-prediction MSE (or flow matching for a velocity expert), AdamW, a cosine learning rate after a warm-up, EMA weights, a
held-out validation loss, and in-progress checkpoints from which a resumed fit continues exactly."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from ccdp import keys
from ccdp.config.plan import steps_of
from ccdp.config.seeds import derive
from ccdp.diffusion import NoiseSchedule
from ccdp.errors import CheckpointError
from ccdp.experts import Expert, Normalizer
from ccdp.train import distributed
from ccdp.train.data import StepData
from ccdp.train.log import LOG_EVERY, NOISE_BUCKETS, VAL_EVERY, LossLog, bucket_columns
from ccdp.util.interrupts import DeferredInterrupt

SAVE_EVERY = 500  # optimizer steps between two in-progress checkpoints


# ------------------------------------------------------------------ the loop
def fit_expert(expert: Expert, rows: TensorDict, present: dict[str, torch.Tensor], train: dict,
               schedule: NoiseSchedule, *, seed: int, desc: str, log: "LossLog", progress: bool = True,
               row_weights: torch.Tensor | None = None, action_normalizer: Normalizer | None = None,
               resume_from: dict | None = None, save_state: Callable[[dict], None] | None = None,
               save_every: int = SAVE_EVERY, phase: str = "demos", validation: StepData | None = None,
               device: torch.device | str | None = None) -> Expert:
    """Train ``expert`` on ``rows`` (ε-prediction MSE; a velocity expert: conditional flow matching on the
    straight path, x_s = (1 − s) a0 + s ε with s ~ U(0, 1) and target ε − a0) and load its EMA weights; returns it.

    Null conditions of a nullable expert: a condition that every row carries is dropped with probability
    ``condition_dropout``; a condition that only some rows carry (a shared network's ``failure``, present in
    the recovery rows only) is null exactly where it is absent, so its null is learned from the rows that
    lack it (the demonstrations) and never from recovery rows whose actions avoid some failure.
    ``row_weights`` [M]: draw each batch with replacement in proportion to them (e.g. equal shares per data
    source); by default every epoch is a fresh permutation.

    ``action_normalizer``: the run's, copied into the expert (it travels in its state; the MLP's
    ``offset_from`` maps z into its space). ``save_state(train_state)`` is called every ``save_every``
    steps, on Ctrl-C (then the KeyboardInterrupt goes on) and at the end; ``resume_from`` (such a
    ``train_state``) continues that training exactly where it stopped: the result equals an uninterrupted run.

    ``log`` gets a row every ``LOG_EVERY`` steps under (``desc``, ``phase``) (:mod:`ccdp.train.log`);
    ``validation``: held-out rows whose loss under the EMA weights is logged every ``VAL_EVERY`` steps, with
    draws of their own (the training's random stream is untouched).

    ``device``: where the fitting runs (the expert comes back on the device it came on; every random draw is
    made on the CPU, so a seed gives the same batches on every device). Under ``torchrun`` (DDP,
    :mod:`ccdp.train.distributed`) each process takes its share of every batch and DDP all-reduces the gradients;
    the batches, and so the trained weights, are those of one process up to floating-point summation order.
    """
    g = torch.Generator().manual_seed(seed)
    conditions = list(expert.conditions)
    for c in conditions:  # fit condition normalizers on the rows where the condition is present
        values = rows[keys.CONDITION_KEYS[c]][present[c]]
        if values.shape[0]:
            expert.normalizers[c].fit(values)
    if action_normalizer is not None:
        expert.core.set_action_normalizer(action_normalizer)
    else:
        expert.core.sync_offset_space()
    absent = {c: (~present[c]) for c in conditions if not present[c].all()}
    if absent and not expert.nullable:
        missing = ", ".join(sorted(absent))
        raise CheckpointError(f"{desc}: some training rows lack the condition(s) {missing}; "
                              "give the expert condition_dropout > 0 so it can learn the null condition")
    home = next((p.device for p in expert.parameters()), torch.device("cpu"))
    device = torch.device(device) if device is not None else home
    expert.to(device)
    if device != schedule.betas.device:
        schedule = copy.deepcopy(schedule).to(device)
    rows, present = rows.to(device), {c: p.to(device) for c, p in present.items()}
    M = rows.batch_size[0]
    batch = min(int(train["batch_size"]), M)
    part, share = distributed.shard(batch)
    model = distributed.wrap(_Denoiser(expert), device)
    steps = steps_of(train, M)
    params = [p for p in expert.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=float(train["lr"]), weight_decay=float(train["weight_decay"]))
    warmup = min(100, steps // 10)
    lr_at = lambda s: (s + 1) / max(warmup, 1) if s < warmup else 0.5 * (1 + math.cos(math.pi * (s - warmup) / max(steps - warmup, 1)))  # noqa: E731
    lr_sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
    ema = copy.deepcopy(expert).requires_grad_(False)
    decay = float(train["ema"])
    dropout = float(getattr(expert, "condition_dropout", 0.0))
    T = schedule.num_steps
    velocity = expert.parameterization == "velocity"
    order = torch.randperm(M, generator=g)
    cursor, start = 0, 0
    if resume_from is not None:
        expert.load_state_dict(resume_from["weights"])
        ema.load_state_dict(resume_from["ema"])
        opt.load_state_dict(resume_from["optimizer"])
        lr_sched.load_state_dict(resume_from["lr_schedule"])
        g.set_state(resume_from["generator"])
        order, cursor, start = resume_from["order"].clone(), int(resume_from["cursor"]), int(resume_from["step"])

    def train_state(step: int) -> dict:  # on the CPU: a checkpoint's format does not depend on the device
        return _to_cpu({"step": step, "steps": steps, "weights": expert.state_dict(), "ema": ema.state_dict(),
                        "optimizer": opt.state_dict(), "lr_schedule": lr_sched.state_dict(),
                        "generator": g.get_state(), "order": order.clone(), "cursor": cursor})

    main = distributed.is_main()
    held_out = ValidationLoss(validation, schedule, seed=seed, device=device) if validation and main else None
    log.begin(desc, phase, start)
    bar = tqdm(range(start, steps), desc=desc, unit="step", disable=None if progress and main else True,
               leave=False, initial=start, total=steps)
    expert.train()
    done = start
    interrupt = DeferredInterrupt()  # Ctrl-C lands between two steps: the state saved on it resumes exactly
    try:
        for step in bar:
            if row_weights is not None:
                idx = torch.multinomial(row_weights, batch, replacement=True, generator=g)
            else:
                if cursor + batch > M:
                    order, cursor = torch.randperm(M, generator=g), 0
                idx = order[cursor:cursor + batch]
                cursor += batch
            a0 = rows["action"][idx]
            if velocity:  # rectified flow: x_s = (1 − s) a0 + s ε, s ~ U(0, 1), target v = ε − a0
                t = torch.rand(batch, generator=g)
                noise = torch.randn(a0.shape, generator=g).to(device)
                s = t.to(device).reshape(-1, *(1,) * (a0.dim() - 1))
                a_t, target = (1 - s) * a0 + s * noise, noise - a0
            else:
                t = torch.randint(0, T, (batch,), generator=g)
                noise = torch.randn(a0.shape, generator=g).to(device)
                a_t, target = schedule.add_noise(a0, noise, t.to(device)), noise
            conds = {c: rows[keys.CONDITION_KEYS[c]][idx] for c in conditions}
            null = None
            if expert.nullable:
                null = {c: ~present[c][idx] if c in absent else (torch.rand(batch, generator=g) < dropout).to(device)
                        for c in conditions}
            mine = _rows(part, a_t, t.to(device), conds, null)  # this process's share of the batch
            loss = torch.nn.functional.mse_loss(model(*mine), target[part])
            opt.zero_grad(set_to_none=True)
            (loss if share == 1.0 else loss * share).backward()  # DDP averages: the batch mean's gradient
            grad_norm = torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            lr_sched.step()
            with torch.no_grad():
                w = min(decay, (1 + step) / (10 + step))
                for pe, p in zip(ema.parameters(), expert.parameters()):
                    pe.lerp_(p, 1 - w)
                for be, b in zip(ema.buffers(), expert.buffers()):
                    be.copy_(b)
            done = step + 1
            last = step == steps - 1
            if step % LOG_EVERY == 0 or last:
                batch_loss = distributed.batch_mean(loss, share).item()
                val = held_out(ema) if held_out is not None and (step % VAL_EVERY == 0 or last) else {}
                log.attach(grad_norm=float(grad_norm), **val)
                log.write(desc, step, batch_loss, lr_sched.get_last_lr()[0])
                bar.set_postfix(loss=f"{batch_loss:.4f}")
            if save_state is not None and save_every and done % save_every == 0 and done < steps:
                save_state(train_state(done))
            interrupt.check()
    except KeyboardInterrupt:
        if save_state is not None:
            save_state(train_state(done))
        raise
    finally:
        interrupt.restore()
        bar.close()
    final = train_state(done)
    expert.load_state_dict(ema.state_dict())
    expert.eval()
    expert.to(home)
    expert.train_state = final  # kept for the checkpoint (not a module attribute that state_dict sees)
    return expert


class _Denoiser(torch.nn.Module):
    """``expert.predict`` as a module's forward, the call DDP wraps (its hooks all-reduce the gradients)."""

    def __init__(self, expert: Expert):
        super().__init__()
        self.expert = expert
        self.velocity = expert.parameterization == "velocity"

    def forward(self, a_t, t, conditions, null_mask):
        if self.velocity:  # t: the straight path's s
            return self.expert.predict_velocity(a_t, t, conditions, null_mask=null_mask)
        return self.expert.predict(a_t, t, conditions, null_mask=null_mask)


def _rows(part: slice, a_t: torch.Tensor, t: torch.Tensor, conds: dict, null: dict | None) -> tuple:
    """The rows ``part`` of a batch's noisy actions, timesteps, conditions and null masks."""
    return (a_t[part], t[part], {c: v[part] for c, v in conds.items()},
            None if null is None else {c: m[part] for c, m in null.items()})


def _to_cpu(state):
    """A nested state (dicts, lists, tensors) with every tensor on the CPU."""
    if isinstance(state, torch.Tensor):
        return state.cpu()
    if isinstance(state, dict):
        return {k: _to_cpu(v) for k, v in state.items()}
    if isinstance(state, (list, tuple)):
        return type(state)(_to_cpu(v) for v in state)
    return state


class ValidationLoss:
    """ε-MSE on held-out rows, overall and per noise-level bucket, under fixed draws (common random numbers:
    every evaluation of a fitting sees the same noise and timesteps, so its curve moves with the weights only).
    A velocity expert answers ε through the map at the same timesteps, so ε and velocity twins compare here.

    Each of the first ``max_rows`` rows is noised once in each of ``NOISE_BUCKETS`` equal ranges of t."""

    def __init__(self, data: StepData, schedule: NoiseSchedule, *, seed: int, max_rows: int = 256,
                 buckets: int = NOISE_BUCKETS, device: torch.device | None = None):
        g = torch.Generator().manual_seed(derive(seed, "validation"))
        n = min(data.rows.batch_size[0], max_rows)
        T = schedule.num_steps
        self.buckets = min(buckets, T)
        edges = torch.linspace(0, T, self.buckets + 1).floor().long()
        low, width = edges[:-1], (edges[1:] - edges[:-1]).clamp(min=1)
        t = low + (torch.rand(n, self.buckets, generator=g) * width).long()  # [n, K]: row i, once per bucket
        a0 = data.rows["action"][:n].repeat_interleave(self.buckets, 0)
        noise = torch.randn(a0.shape, generator=g)
        at = schedule.betas.device
        a_t = schedule.add_noise(a0.to(at), noise.to(at), t.reshape(-1).to(at))
        self.t, self.noise, self.a_t = t.reshape(-1).to(device), noise.to(device), a_t.to(device)
        self.conditions = {c: data.rows[keys.CONDITION_KEYS[c]][:n].repeat_interleave(self.buckets, 0).to(device)
                           for c in data.present}
        self.null = {c: (~p[:n]).repeat_interleave(self.buckets, 0).to(device) for c, p in data.present.items()}

    @torch.no_grad()
    def __call__(self, model: Expert) -> dict[str, float]:
        was_training = model.training
        model.eval()
        try:
            eps = model.predict(self.a_t, self.t, self.conditions, null_mask=self.null if model.nullable else None)
        finally:
            model.train(was_training)
        per_row = (eps - self.noise).pow(2).flatten(1).mean(1).reshape(-1, self.buckets)  # [n, K]
        out = {"val_loss": per_row.mean().item()}
        out.update({column: v.item() for column, v in zip(bucket_columns(self.buckets), per_row.mean(0))})
        return out
