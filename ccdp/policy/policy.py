"""CCDPPolicy: the sampler over a composed expert graph, as a TorchRL policy.

The policy reads the observation x_t, the history h_t^H and the failure memory
z_{1:N} from the env's tensordict, samples a chunk of L actions with the
recipe's sampler over the composed ε̂ (paper eq. 5), un-normalizes it, and
writes the chunk and its first p waypoints (the action the env executes).

DP is the same policy with a one-expert graph; DP* adds a
:class:`RegionSelector` that writes the region condition before sampling.

Noise streams. When the tensordict carries the env's episode ids
(``keys.EPISODE``), every episode draws its sampling noise and region picks
from its own generator, seeded from (policy seed, episode id) and advanced
only by that episode's own decisions: a scene's actions do not depend on the
batch it is evaluated in. Without episode ids, one generator serves the batch. The chunk a
scene kept last (for ``candidates.keep: coherent``) is kept the same way, by episode id (else by row).

Devices. The policy's generators live on its device (``policy.to("cuda")`` moves them: the
shared one is reseeded there, the per-episode ones are made anew on it), so CUDA sampling draws
its noise on the GPU. A CUDA generator's stream differs from a CPU one's: runs are seeded and
repeatable per device, not equal across devices.

Any leading batch shape is accepted (e.g. [2, 1] inside TorchRL's
``SerialEnv``/``ParallelEnv``): the policy samples over the flattened batch and
writes its outputs back in the tensordict's shape.

Deployment (LeRobot's habits), outside a TorchRL env loop::

    policy = CCDPPolicy.from_run("runs/bp/ccdp", device="cpu")
    policy.reset()                                   # a new episode: empty action queue and failure memory
    action = policy.select_action(observation_td)    # the next of the chunk's p executed waypoints
    policy.record_outcome(failed=True)               # the attempt failed: remember its key feature

``select_action`` samples a new chunk when its queue is empty and returns one
waypoint [B, d_a] per call; the observation TensorDict carries ``observation``
(and ``history`` when H > 0), batch [] or [B]. ``record_outcome`` records, for
the batch rows that failed, the key feature of the last sampled chunk (``action``)
or the one given (``final_state=``, ``primitive=``) in the policy's own
:class:`~ccdp.policy.memory.FailureMemory`, so the next chunk is sampled away from it.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite, Unbounded

from ccdp import keys
from ccdp.errors import PolicyInputError
from ccdp.composers import ComposedEps
from ccdp.util.devices import resolve_device
from ccdp.diffusion import Sampler
from ccdp.experts import Normalizer
from ccdp.policy.memory import FailureMemory
from ccdp.policy.regions import RegionSelector
from ccdp.policy.candidates import CandidateSelector, backward_coherence


class CCDPPolicy(TensorDictModuleBase):
    """Sampler + composed graph + action chunking, as a TensorDictModule.

    Args:
        eps: the composed ε̂ module (:func:`ccdp.composers.compose`).
        sampler: a DDPM or DDIM sampler over the experts' noise schedule.
        action_normalizer: maps env actions to the experts' normalized space.
        predict, execute: L (predicted chunk length) and p (executed waypoints).
        action_low, action_high: the env's action bounds (the chunk is clipped to them).
        selector: DP*'s :class:`RegionSelector`, or None.
        seed: seeds the policy's own generator (sampling noise and region picks).
        memory: the failure memory that :meth:`record_outcome` feeds (deployment); in an env loop the
            env's :class:`~ccdp.policy.memory.FailureMemory` transform provides the failures instead.
        candidates: a :class:`~ccdp.policy.candidates.CandidateSelector` (recipe ``candidates``), or None: a scene then
            draws K chunks and keeps one that repeats no recorded failure (the most likely, when ranked).
        key_encoder: a learned key feature's encoder (``failures.feature: learned``), or None: the policy then
            writes the code z = E(chunk) of every chunk it predicts (``keys.CHUNK_FEATURE``), which the failure
            memory records when the attempt fails.
    """

    def __init__(self, eps: ComposedEps, sampler: Sampler, action_normalizer: Normalizer, *, predict: int,
                 execute: int, action_low, action_high, selector: RegionSelector | None = None, seed: int = 0,
                 memory: FailureMemory | None = None, candidates: CandidateSelector | None = None,
                 key_encoder: torch.nn.Module | None = None):
        super().__init__()
        self.key_encoder = key_encoder
        self.candidates = candidates
        self.memory = memory
        self._queue: list[torch.Tensor] = []
        self._last: TensorDictBase | None = None
        self.eps = eps
        self.sampler = sampler
        self.action_normalizer = action_normalizer
        self.predict = int(predict)
        self.execute = int(execute)
        self.selector = selector
        self.register_buffer("action_low", torch.as_tensor(action_low, dtype=torch.float32))
        self.register_buffer("action_high", torch.as_tensor(action_high, dtype=torch.float32))
        self.seed = int(seed)
        self.generator = torch.Generator(device=self.device).manual_seed(self.seed)
        self._episode_generators: dict[int, torch.Generator] = {}
        self._previous_chunks: dict[int, torch.Tensor] = {}  # keep: coherent: each scene's last chunk (normalized)
        wanted = [k for k in eps.in_keys if k not in (keys.NOISY_ACTION, keys.TIMESTEP, keys.REGION)]
        if selector is not None or candidates is not None:
            wanted += [k for k in (keys.FAILURE_FEATURES, keys.FAILURE_MASK) if k not in wanted]
        if candidates is not None and candidates.rank is not None:  # keep: likely reads the expert's conditions
            wanted += [k for k in candidates.rank.expert.in_keys
                       if k not in wanted and k not in (keys.NOISY_ACTION, keys.TIMESTEP)]
        self.in_keys = wanted
        self.out_keys = ([keys.ACTION, keys.ACTION_CHUNK, keys.DIVERGED, keys.CLIPPED_STEPS, keys.EVALUATIONS]
                         + ([keys.REGION] if selector else []) + ([keys.CHUNK_FEATURE] if key_encoder is not None else []))

    @classmethod
    def from_run(cls, path, device: str | torch.device = "cpu", seed: int = 0) -> "CCDPPolicy":
        """The policy of a trained run directory, on ``device`` (``cpu``, ``cuda``, ``cuda:N``), whatever device the
        run was trained on."""
        from ccdp.policy.assembly import build_policy
        from ccdp.runs.loading import load_run

        device = resolve_device(device, flag="device")
        return build_policy(load_run(path, device=device), seed=seed).to(device)

    # ----------------------------------------------------------- deployment
    def reset(self) -> None:
        """Start a new episode: drop the queued waypoints and forget every recorded failure."""
        self._queue, self._last = [], None
        self._previous_chunks.clear()
        if self.memory is not None:
            self.memory.clear()

    @torch.no_grad()
    def select_action(self, observation: TensorDictBase) -> torch.Tensor:
        """The next executed waypoint [B, d_a] (or [d_a] for an unbatched observation), on the policy's device.

        Refused (:class:`~ccdp.errors.PolicyInputError`): an observation that is not a TensorDict, one with
        non-finite values, and a batch size other than the recorded failures' (call :meth:`reset` first)."""
        self._check_observation(observation)
        unbatched = observation.batch_dims == 0
        td = (observation.unsqueeze(0) if unbatched else observation.clone(False)).to(self.device)
        if not self._queue:
            if self.memory is not None:
                recorded = self.memory.recorded_batch()
                if recorded is not None and recorded != td.batch_size[0]:
                    raise PolicyInputError(f"select_action: a batch of {td.batch_size[0]} observations, but the "
                                           f"failure memory holds failures of {recorded} scenes; call reset() "
                                           "before changing the batch size")
                self.memory.fill(td)
            self._last = self.forward(td)
            self._queue = list(self._last[keys.ACTION].unbind(-2))
        action = self._queue.pop(0)
        return action[0] if unbatched else action

    def _scene_ids(self, episodes: torch.Tensor | None, n: int) -> list[int]:
        """Each row's key in the per-scene state: its episode id, else its row."""
        return list(range(n)) if episodes is None else episodes.reshape(-1).tolist()

    def _coherence(self, normalized: torch.Tensor, rows: torch.Tensor, episodes, n: int) -> torch.Tensor:
        """[R]: each normalized candidate's backward coherence with its scene's previous chunk (0 for a scene's
        first)."""
        previous = [self._previous_chunks.get(e) for e in self._scene_ids(episodes, n)]
        has = torch.tensor([p is not None for p in previous], device=normalized.device)
        blank = torch.zeros_like(normalized[0])
        stacked = torch.stack([blank if p is None else p for p in previous])
        rows_previous, rows_have = stacked[rows], has[rows]
        errors = backward_coherence(normalized, rows_previous, self.execute, self.candidates.decay)
        return torch.where(rows_have, errors, torch.zeros_like(errors))

    def _remember_chunks(self, kept: torch.Tensor, episodes, n: int) -> None:
        """The normalized chunks kept this step, by scene: the next step's coherence compares against them."""
        self._previous_chunks = {e: kept[i] for i, e in enumerate(self._scene_ids(episodes, n))}

    def _check_observation(self, observation) -> None:
        needed = [k for k in self.in_keys if k not in (keys.FAILURE_FEATURES, keys.FAILURE_MASK)]
        if not isinstance(observation, TensorDictBase):
            raise PolicyInputError(f"select_action: expects a TensorDict holding {', '.join(map(str, needed))} "
                                   f"(e.g. TensorDict({{'observation': x}}, batch_size=[B])), got "
                                   f"{type(observation).__name__}")
        for key in needed:
            value = observation.get(key, None)
            if value is None:
                raise PolicyInputError(f"select_action: the observation TensorDict has no {key!r} "
                                       f"(the policy reads {', '.join(map(str, needed))})")
            if value.is_floating_point() and not torch.isfinite(value).all():
                raise PolicyInputError(f"select_action: {key!r} holds non-finite values (NaN or inf); no action "
                                       "is sampled from it")

    def record_outcome(self, failed, final_state: torch.Tensor | None = None,
                       primitive: torch.Tensor | None = None) -> None:
        """Record the last chunk's attempt as failed (bool or bool [B]) in the policy's failure memory."""
        if self.memory is None or self._last is None:
            raise RuntimeError("record_outcome needs a policy built from a run (from_run) and a sampled chunk")
        B = self._last.batch_size[0]
        failed = torch.as_tensor(failed, dtype=torch.bool).reshape(-1).expand(B)
        nxt = TensorDict({}, batch_size=[B])
        if final_state is not None:
            nxt[keys.FINAL_STATE] = torch.as_tensor(final_state, dtype=torch.float32).reshape(B, -1)
        if primitive is not None:
            nxt[keys.PRIMITIVE] = torch.as_tensor(primitive, dtype=torch.float32).reshape(B, -1)
        self.memory.record(failed, self.memory.feature_fn(self._last, nxt).reshape(B, -1))
        self._queue = []  # the attempt is over: the next call samples a fresh chunk

    @property
    def action_dim(self) -> int:
        return self.action_low.shape[-1]

    @property
    def device(self) -> torch.device:
        """Where the policy samples (its buffers' device)."""
        return self.action_low.device

    @property
    def spec(self) -> Composite:
        """What :meth:`forward` writes, per batch row. A TorchRL collector reads it instead of running the policy
        once to learn its outputs (a run that would advance the noise streams; in worker processes nobody could
        restart them afterwards)."""
        out = {keys.ACTION: Unbounded(shape=(self.execute, self.action_dim)),
               keys.ACTION_CHUNK: Unbounded(shape=(self.predict, self.action_dim)),
               keys.DIVERGED: Unbounded(shape=(1,), dtype=torch.bool),
               keys.CLIPPED_STEPS: Unbounded(shape=(1,), dtype=torch.long),
               keys.EVALUATIONS: Unbounded(shape=(1,), dtype=torch.long)}
        if self.selector is not None:
            out[keys.REGION] = Unbounded(shape=(self.selector.num_regions,))
        if self.key_encoder is not None:
            out[keys.CHUNK_FEATURE] = Unbounded(shape=(self.key_encoder.dim,))
        return Composite(out, shape=(), device=self.device)

    def _apply(self, fn, recurse: bool = True):
        """``.to(device)``: the buffers move, and the generators follow them (reseeded on the new device)."""
        super()._apply(fn, recurse)
        if self.generator.device != self.device:
            self.generator = torch.Generator(device=self.device)
            self.reseed(self.seed)
        return self

    def reseed(self, seed: int) -> None:
        self.seed = int(seed)
        self.generator.manual_seed(self.seed)
        self._episode_generators.clear()
        self._previous_chunks.clear()

    def generators(self, episodes: torch.Tensor | None) -> torch.Generator | list[torch.Generator]:
        """One generator per row, keyed by episode id (kept while the episode goes on), or the shared one."""
        if episodes is None:
            return self.generator
        current = {}
        for e in episodes.reshape(-1).tolist():
            g = self._episode_generators.get(e)
            if g is None:
                g = torch.Generator(device=self.device)
                g.manual_seed(int(np.random.SeedSequence([self.seed, e]).generate_state(1)[0]))
            current[e] = g
        self._episode_generators = current
        return [current[e] for e in episodes.reshape(-1).tolist()]

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        batch = td.batch_size
        n = batch.numel()
        present = td.keys(include_nested=True)
        work = TensorDict({k: td.get(k).reshape(n, *td.get(k).shape[len(batch):]) for k in self.in_keys
                           if k in present}, batch_size=[n]).to(self.device)
        episodes = td.get(keys.EPISODE) if keys.EPISODE in present else None
        generator = self.generators(episodes)
        if self.selector is not None:
            region = self.selector(work, generator=generator)
            work[keys.REGION] = region
            td[keys.REGION] = region.reshape(*batch, -1)
        counts, sampled = None, work
        if self.candidates is not None:  # K candidate rows per scene, contiguous
            counts = self.candidates.counts(work[keys.FAILURE_MASK])
            rows = torch.repeat_interleave(torch.arange(n, device=counts.device), counts)
            sampled = work[rows]
            if not isinstance(generator, torch.Generator):
                generator = [generator[i] for i in rows.tolist()]
        normalized = self.sampler.sample(self.eps, sampled, (self.predict, self.action_dim), generator=generator)
        chunk = self.action_normalizer.unnormalize(normalized)
        chunk = torch.maximum(torch.minimum(chunk, self.action_high), self.action_low)
        nonfinite, clipped = self.sampler.last_nonfinite, self.sampler.last_clipped_steps
        per_sample = self.sampler.last_evaluations  # each drawn chunk's ε̂ evaluations
        evaluations = (torch.full((n,), per_sample, dtype=torch.long, device=chunk.device) if counts is None
                       else counts * per_sample)
        if counts is not None:
            rank, errors = self.candidates.rank, None
            if rank is not None:  # only the rows of scenes that drew several candidates need a likelihood
                contested = (counts > 1)[rows]
                errors = torch.zeros(chunk.shape[0], dtype=chunk.dtype, device=chunk.device)
                if contested.any():
                    errors[contested] = rank(sampled[contested], self.action_normalizer.normalize(chunk[contested]))
                evaluations = evaluations + torch.where(counts > 1, counts * rank.evaluations, 0)
            coherent = self.candidates.keep == "coherent"
            if coherent:
                normalized = self.action_normalizer.normalize(chunk)  # of the clipped chunks, as executed
                errors = self._coherence(normalized, rows, episodes, n)
            kept = self.candidates.choose(chunk, counts, work[keys.FAILURE_FEATURES], work[keys.FAILURE_MASK], errors)
            if coherent:
                self._remember_chunks(normalized[kept], episodes, n)
            chunk, nonfinite, clipped = chunk[kept], nonfinite[kept], clipped[kept]
        chunk = chunk.reshape(*batch, *chunk.shape[1:])
        td[keys.ACTION_CHUNK] = chunk
        td[keys.ACTION] = chunk[..., : self.execute, :].clone()
        td[keys.DIVERGED] = nonfinite.reshape(*batch, 1)
        td[keys.CLIPPED_STEPS] = clipped.reshape(*batch, 1)
        td[keys.EVALUATIONS] = evaluations.reshape(*batch, 1)
        if self.key_encoder is not None:
            td[keys.CHUNK_FEATURE] = self.key_encoder(chunk)
        return td
