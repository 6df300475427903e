"""The generic reverse-diffusion loop: :class:`Sampler`, its guarded x̂0, flags and coefficient table.

One sampling loop lives in :class:`Sampler`; a subclass (:mod:`ccdp.diffusion.ddpm`,
:mod:`ccdp.diffusion.ddim`) only says which timesteps it visits (:meth:`Sampler.timesteps`)
and how one update goes (:meth:`Sampler.update` with its :meth:`Sampler.coefficients`).
The samplers know nothing of experts: they call an ε module on a TensorDict and read back
its ``"eps"``.

Every step first forms the predicted clean sample
x̂0 = (x_t - sqrt(1 - ᾱ_t) ε) / sqrt(ᾱ_t), then guards it:

* non-finite entries of ε or x̂0 are replaced (x̂0 := 0), so a sample never
  turns NaN, and the sample is flagged (``StepOutput.nonfinite``; over a whole
  :meth:`Sampler.sample`, ``last_nonfinite``);
* with ``clip_x0`` set, x̂0 is clamped to [-clip_x0, clip_x0] (actions are
  normalized to [-1, 1]); a step where the clamp changed x̂0 is flagged
  (``StepOutput.clipped``; counted per sample in ``last_clipped_steps``);
* wherever x̂0 changed, ε is recomputed from it, ε = (x_t - sqrt(ᾱ_t) x̂0) / sqrt(1 - ᾱ_t),
  as diffusers does, so DDIM's direction term agrees with the clipped x̂0.

A sampler may carry a corrector (:mod:`ccdp.diffusion.correctors`: SMC particles with
Feynman–Kac weights, or Langevin steps), which hooks into the same loop through
``corrector.start`` / ``run.after_step`` / ``run.select``.

Cost: at batch 1 a step's tensor ops, not the network's flops, set the time. The loop
therefore looks the coefficients of every visited step up in a table computed once per schedule,
dtype, device and settings (:meth:`Sampler.coefficient_table`; the same float64 arithmetic, cast
the same way, as :meth:`Sampler.step`, so the same bits), hands the ε module timestep tensors
that are stride-0 views of one buffer (a row of equal timesteps, which the MLP's time embedding
recognizes and looks up), replaces non-finite x̂0 entries with one ``nan_to_num`` (a finite x̂0
implies a finite ε), skips DDPM's unused ε recomputation, keeps each step's raw x̂0 and derives
both flags from them in one reduction every few steps (or before a corrector resamples), and
reads and writes the TensorDict through :mod:`ccdp.tdio`: about 11 tensor ops per step.
``benchmarks/step_overhead.py`` times it against TorchRL's ``DiffusionActor``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase
from torch import nn

from ccdp import keys, tdio
from ccdp.diffusion.schedule import NoiseSchedule, _per_sample

if TYPE_CHECKING:
    from ccdp.diffusion.correctors import Corrector


def _coefficient(value: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A float64 per-sample coefficient, cast to `like`'s dtype and shaped to broadcast over it."""
    return _per_sample(value.to(like.dtype), like)


def _standard_normal(like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(like.shape, generator=generator, dtype=like.dtype, device=like.device)


Generators = torch.Generator | Sequence[torch.Generator] | None


def draw_normal(shape: Sequence[int], generator: Generators, *, dtype=torch.float32,
                device=None) -> torch.Tensor:
    """N(0, I) of ``shape``; with a sequence of generators, row ``b`` (the first dimension) comes from ``generator[b]``.

    Per-row generators make a row's noise independent of the batch it is sampled in: the
    same scene gets the same draws whether it is evaluated alone or among 100 others.
    """
    if generator is None or isinstance(generator, torch.Generator):
        return torch.randn(tuple(shape), generator=generator, dtype=dtype, device=device)
    if len(generator) != shape[0]:
        raise ValueError(f"{len(generator)} generators for a batch of {shape[0]}")
    rows = [torch.randn(tuple(shape[1:]), generator=g, dtype=dtype, device=g.device) for g in generator]
    return torch.stack(rows).to(device)


@dataclasses.dataclass
class StepOutput:
    """What one reverse step produced (as diffusers' scheduler outputs)."""

    prev_sample: torch.Tensor  # x_{t_prev} [*batch, *action_shape]
    pred_x0: torch.Tensor  # the guarded x̂0 the step used
    nonfinite: torch.Tensor  # bool [*batch]: ε or x̂0 had non-finite entries (replaced)
    clipped: torch.Tensor  # bool [*batch]: the x̂0 clamp changed the prediction


class _Flags:
    """The per-row flags of one :meth:`Sampler.sample` call, folded lazily.

    Each step only appends its raw (unguarded) x̂0, so that a step costs no reduction; :meth:`fold`
    derives both flags from what was appended (non-finite: some entry is not finite; clipped: some
    finite entry lies outside [-clip, clip], exactly where the clamp changes the guarded x̂0), every
    :attr:`FOLD_EVERY` steps, at the end, and before a corrector moves rows between particles.
    """

    FOLD_EVERY = 25  # bounds the raw x̂0 kept (steps × batch × action)

    def __init__(self, batch: tuple, device, clip: float | None):
        self.batch = batch
        self.clip = clip
        self.nonfinite = torch.zeros(batch, dtype=torch.bool, device=device)
        self.clipped = torch.zeros(batch, dtype=torch.long, device=device)
        self.raw: list[torch.Tensor] = []

    def add(self, raw_x0: torch.Tensor) -> None:
        self.raw.append(raw_x0)
        if len(self.raw) >= self.FOLD_EVERY:
            self.fold()

    def fold(self) -> None:
        if not self.raw:
            return
        raw = torch.stack(self.raw).reshape(len(self.raw), *self.batch, -1)
        self.raw = []
        finite = torch.isfinite(raw)
        self.nonfinite |= ~finite.all(-1).all(0)
        if self.clip is not None:
            self.clipped += (finite & (raw.abs() > self.clip)).any(-1).sum(0)

    def reindex(self, ancestors: torch.Tensor) -> None:
        self.fold()
        self.nonfinite, self.clipped = self.nonfinite[ancestors], self.clipped[ancestors]


class Sampler(nn.Module):
    """Base class: the generic reverse-diffusion loop over a :class:`NoiseSchedule`.

    A subclass says which timesteps it visits (:meth:`timesteps`), which per-step coefficients
    its update needs (:meth:`coefficients`, float64 per sample) and how the update goes
    (:meth:`update`). :meth:`step` (one step at any per-sample timesteps) and :meth:`sample`
    (the loop) both run that one update; :meth:`sample` takes the coefficients of its visited
    steps from a table it computes once per schedule, dtype, device and sampler settings
    (:meth:`coefficient_table`), as the Python numbers the float32 (or x's dtype) per-sample
    coefficients would hold, so a step is about 13 tensor ops and the same bits as :meth:`step`.
    A subclass that overrides :meth:`step` or :meth:`denoise` itself gets the plain loop
    (each step through ``self.step``) instead.

    Attributes (set by :meth:`sample`, for the last call):
        last_nonfinite: bool [*batch]: the sample met a non-finite ε or x̂0 in
            some step (a diverged sample).
        last_clipped_steps: long [*batch]: in how many steps the x̂0 clamp
            changed the prediction.
        last_evaluations: int: how many times each returned sample's ε̂ was evaluated (the reverse
            steps and the corrector's moves, times its particles): the sample's denoising cost.
    """

    #: whether :meth:`update` reads ε (DDIM's direction term); DDPM's posterior mean needs x̂0 only,
    #: so its loop skips recomputing ε from the clamped x̂0.
    update_reads_eps = True

    def __init__(self, schedule: NoiseSchedule, clip_x0: float | None = 1.0, corrector: "Corrector | None" = None):
        super().__init__()
        if clip_x0 is False:
            clip_x0 = None
        if clip_x0 is not None and not float(clip_x0) > 0:
            raise ValueError(f"clip_x0 must be positive or None, got {clip_x0}")
        self.schedule = schedule
        self.clip_x0 = None if clip_x0 is None else float(clip_x0)
        self.last_nonfinite: torch.Tensor | None = None
        self.last_clipped_steps: torch.Tensor | None = None
        self.last_evaluations: int = 0
        self.corrector = None
        self._table: tuple | None = None  # (key, table): see coefficient_table
        if corrector is not None:
            self.set_corrector(corrector)

    def set_corrector(self, corrector: "Corrector | None") -> None:
        """Attach (or, with None, detach) a corrector; SMC is refused on a deterministic step (ValueError)."""
        if corrector is not None and corrector.needs_stochastic_step() and not self.stochastic():
            raise ValueError(f"{corrector!r} needs a stochastic step (its resampled copies would never separate); "
                             f"{type(self).__name__} with eta = 0 is deterministic")
        self.corrector = corrector

    def stochastic(self) -> bool:
        """Whether a step adds noise (SMC needs it)."""
        return True

    def timesteps(self) -> torch.Tensor:
        """The training timesteps visited, in descending order (long [num_sampling_steps])."""
        raise NotImplementedError

    def coefficients(self, t: torch.Tensor, t_prev: torch.Tensor) -> dict[str, torch.Tensor]:
        """The update's coefficients for steps t -> t_prev (long, any shape): name -> float64 of that shape."""
        raise NotImplementedError

    def update(self, x_t: torch.Tensor, x0: torch.Tensor, eps: torch.Tensor | None, c: dict,
               noise: torch.Tensor | None) -> torch.Tensor:
        """x_{t_prev} from the guarded x̂0 (and ε, if :attr:`update_reads_eps`); ``c``: :meth:`coefficients`,
        each a Python number or a tensor that broadcasts over x_t. `noise` is None when not :meth:`stochastic`."""
        raise NotImplementedError

    @staticmethod
    def with_noise(mean: torch.Tensor, sigma, noise: torch.Tensor | None) -> torch.Tensor:
        """mean + σ z; nothing is added on a deterministic step (``noise`` None) or where σ is the number 0
        (the final step: its noise is drawn all the same, so the generator's stream does not depend on it)."""
        if noise is None or (isinstance(sigma, float) and sigma == 0.0):
            return mean
        return mean + sigma * noise

    def coefficients_key(self) -> tuple:
        """The settings :meth:`coefficients` depends on besides the schedule (part of the table's cache key)."""
        return ()

    def coefficient_table(self, dtype: torch.dtype, device) -> tuple[torch.Tensor, list[tuple[float, float, dict]]]:
        """(timesteps [n + 1] long with a final -1, [(sqrt ᾱ_t, sqrt(1 − ᾱ_t), coefficients)] per visited step).

        The numbers are the float64 values cast to ``dtype`` (as :meth:`step` casts them), held as
        Python floats. Cached; recomputed when the schedule's ᾱ (its storage or version), the dtype,
        the device, the visited timesteps or :meth:`coefficients_key` change.
        """
        abar = self.schedule.alphas_cumprod_f64
        timesteps = self.timesteps().to(abar.device)
        key = (dtype, torch.device(device) if device is not None else abar.device, abar.data_ptr(), abar._version,
               abar.device, tuple(timesteps.tolist()), self.coefficients_key())
        cached = getattr(self, "_table", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        t_all = torch.cat([timesteps, timesteps.new_full((1,), -1)])
        t, t_prev = t_all[:-1], t_all[1:]
        alpha_bar = self.schedule.alpha_bar(t)
        columns = {"sqrt_abar": alpha_bar.sqrt(), "sqrt_one_minus_abar": (1 - alpha_bar).sqrt(),
                   **self.coefficients(t, t_prev)}
        values = {name: value.to(dtype).tolist() for name, value in columns.items()}
        steps = [(values["sqrt_abar"][k], values["sqrt_one_minus_abar"][k],
                  {name: values[name][k] for name in columns if name not in ("sqrt_abar", "sqrt_one_minus_abar")})
                 for k in range(len(t))]
        table = (t_all.to(device), steps)
        self._table = (key, table)
        return table

    def _guard(self, eps: torch.Tensor, x_t: torch.Tensor, sqrt_abar, sqrt_one_minus_abar, need_eps: bool):
        """The module docstring's guarded x̂0 -> (x̂0, ε or None, the raw x̂0 before the guard).

        ``x̂0`` finite implies ε finite (sqrt(1 − ᾱ) > 0 and x_t finite), so the raw x̂0 tells both
        flags (see :class:`_Flags`); ``nan_to_num`` to 0 is ``where(isfinite(x̂0), x̂0, 0)``."""
        raw = (x_t - sqrt_one_minus_abar * eps) / sqrt_abar
        x0 = torch.nan_to_num(raw, nan=0.0, posinf=0.0, neginf=0.0)
        if self.clip_x0 is not None:
            x0 = x0.clamp(-self.clip_x0, self.clip_x0)
            if need_eps:
                eps = (x_t - sqrt_abar * x0) / sqrt_one_minus_abar
        elif need_eps:
            eps = torch.where(torch.isfinite(raw), eps, (x_t - sqrt_abar * x0) / sqrt_one_minus_abar)
        return x0, (eps if need_eps else None), raw

    def denoise(self, eps: torch.Tensor, t: torch.Tensor, x_t: torch.Tensor):
        """The guarded prediction described in the module docstring -> (x̂0, ε, nonfinite [*batch], clipped [*batch])."""
        alpha_bar = self.schedule.alpha_bar(t)
        batch = alpha_bar.shape
        x0, eps, raw = self._guard(eps, x_t, _coefficient(alpha_bar.sqrt(), x_t),
                                   _coefficient((1 - alpha_bar).sqrt(), x_t), need_eps=True)
        flags = _Flags(tuple(batch), x_t.device, self.clip_x0)
        flags.add(raw)
        flags.fold()
        return x0, eps, flags.nonfinite, flags.clipped.bool()

    def step(self, eps: torch.Tensor, t: torch.Tensor, t_prev: torch.Tensor, x_t: torch.Tensor,
             noise: torch.Tensor | None = None, generator: torch.Generator | None = None) -> StepOutput:
        """One reverse update x_t -> x_{t_prev}; `t`, `t_prev` are long [*batch], t_prev < 0 is the last step."""
        x0, eps, nonfinite, clipped = self.denoise(eps, t, x_t)
        t = torch.as_tensor(t, device=x_t.device)
        t_prev = torch.as_tensor(t_prev, device=x_t.device)
        c = {name: _coefficient(value, x_t) for name, value in self.coefficients(t, t_prev).items()}
        if not self.stochastic():
            noise = None
        elif noise is None:
            noise = _standard_normal(x_t, generator)
        return StepOutput(self.update(x_t, x0, eps, c, noise), x0, nonfinite, clipped)

    def _tabled(self) -> bool:
        """Whether :meth:`sample` may run its tabled loop: this class keeps the base step and denoise."""
        cls = type(self)
        return cls.step is Sampler.step and cls.denoise is Sampler.denoise

    @torch.no_grad()
    def sample(self, eps_module: Callable[[TensorDictBase], TensorDictBase], td: TensorDictBase,
               action_shape: Sequence[int], generator: Generators = None) -> torch.Tensor:
        """Draw a^0 [*td.batch_size, *action_shape], starting from a^T ~ N(0, I) drawn with `generator`.

        At each step, writes ``keys.NOISY_ACTION`` (x_t) and ``keys.TIMESTEP`` (t, long
        [*batch]) into `td`, calls ``eps_module(td)`` and reads ``keys.EPS`` from the
        TensorDict it returns. Runs under ``torch.no_grad``: no autograd graph is kept.

        `generator` is one ``torch.Generator`` for the whole batch, or (for a 1-D batch) a
        sequence of one generator per row; then every row's a^T and step noise come from
        its own generator, all drawn up front, so a row's sample does not depend on the batch.

        With a :attr:`corrector` (:mod:`ccdp.diffusion.correctors`), the same loop runs over
        ``corrector.start(...).td``: for K particles, `td` repeated to [B·K] rows (each
        scene's K rows contiguous; `td` itself is then not written), with scene b's
        generator drawing all noise of its K particles; after every step
        ``run.after_step`` may move the rows (Langevin) or reweight and resample them
        (SMC; the flags follow the ancestors), and ``run.select()`` picks each scene's
        returned row, whose flags ``last_nonfinite`` / ``last_clipped_steps`` report.
        """
        scenes = tuple(td.batch_size)
        calls = 0

        def counted(rows: TensorDictBase) -> TensorDictBase:  # every call evaluates ε̂ on every row once
            nonlocal calls
            calls += 1
            return eps_module(rows)

        reference = self.schedule.alphas_cumprod
        dtype, device = reference.dtype, reference.device
        tabled = self._tabled()
        if tabled:
            t_all, table = self.coefficient_table(dtype, device)
            num_steps = len(table)
        else:
            timesteps = self.timesteps().tolist()
            num_steps = len(timesteps)
        per_row = generator is not None and not isinstance(generator, torch.Generator)
        particles = 1 if self.corrector is None else self.corrector.particles
        if per_row:  # [B·K, 1 + steps, *action_shape]: a^T, then one noise per step; scene b's from generator[b]
            draws = draw_normal((scenes[0], particles, 1 + num_steps, *action_shape), generator,
                                dtype=dtype, device=device).flatten(0, 1).unbind(1)
        run = None
        if self.corrector is not None:
            run = self.corrector.start(self, td, num_steps, action_shape, generator)
            td = run.td
        batch = tuple(td.batch_size)
        if per_row:
            x = draws[0]
        else:
            x = torch.randn(batch + tuple(action_shape), generator=generator, dtype=dtype, device=device)
        flags = _Flags(batch, device, self.clip_x0)
        stochastic = self.stochastic()
        if tabled:  # every step's timestep tensor [*batch]: stride-0 views of the table's buffer (all rows equal)
            t_rows = t_all.reshape(-1, *(1,) * len(batch)).expand(num_steps + 1, *batch).unbind(0)
            need_eps = self.update_reads_eps
        for k in range(num_steps):
            if tabled:
                t_now, t_next = t_rows[k], t_rows[k + 1]
            else:
                t_now = torch.full(batch, timesteps[k], dtype=torch.long, device=device)
                t_next = torch.full_like(t_now, timesteps[k + 1] if k + 1 < num_steps else -1)
            tdio.put(td, keys.NOISY_ACTION, x)
            tdio.put(td, keys.TIMESTEP, t_now)
            returned = counted(td)
            eps = tdio.get(returned, keys.EPS)
            if eps is None:
                raise KeyError(f"the eps module returned a TensorDict without {keys.EPS!r}")
            noise = draws[1 + k] if per_row else None
            if tabled:
                sqrt_abar, sqrt_one_minus_abar, c = table[k]
                x0, eps, raw = self._guard(eps, x, sqrt_abar, sqrt_one_minus_abar, need_eps)
                flags.add(raw)
                if not stochastic:
                    noise = None
                elif noise is None:
                    noise = _standard_normal(x, generator)
                x_prev = self.update(x, x0, eps, c, noise)
            else:
                out = self.step(eps, t_now, t_next, x, noise=noise,
                                generator=None if per_row else generator)
                flags.nonfinite |= out.nonfinite
                flags.clipped += out.clipped
                x_prev = out.prev_sample
            if run is None:
                x = x_prev
                continue
            correction = run.after_step(k, t_now, t_next, x, x_prev, returned, counted)
            x = correction.prev_sample
            if correction.nonfinite is not None:
                flags.nonfinite |= correction.nonfinite
            if correction.ancestors is not None:
                flags.reindex(correction.ancestors)
        flags.fold()
        nonfinite, clipped = flags.nonfinite, flags.clipped
        if run is not None and particles > 1:
            chosen = run.select()
            x, nonfinite, clipped = x[chosen], nonfinite[chosen], clipped[chosen]
        self.last_nonfinite = nonfinite
        self.last_clipped_steps = clipped
        self.last_evaluations = calls * particles
        return x
