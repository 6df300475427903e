"""Candidate chunks: draw K per scene, drop those that repeat a failure, keep the best (recipe ``candidates``).

Beyond the paper. CCDP's recovery terms make a chunk near a recorded failure unlikely, not impossible
(learned holes leak: docs/results/history.md, "Where the composition loses"), and a composed sample can land between the
demonstrated modes. With ``candidates: {count: K, ...}`` a scene draws K chunks from the recipe's sampler (the
composed graph, its corrector included) in one batched call and keeps one of them:

* ``reject: true`` (default) drops every candidate whose key feature lies within δ_z of a recorded failure
  (squared distance in the normalized units of ``failures.delta_z``, the repeat-failure metric's own test;
  ``delta_z:`` in the section sets another radius for the rejection alone).
  This needs a key feature that follows from the chunk alone (``TaskEnv.chunk_features()``): ``action`` (the
  chunk), ``primitive`` (the task's own classifier, tested against the executed primitive) or
  ``final_state`` where the task models it (``predict_final_state``, e.g. OP's release point, tested against
  the settled physics); a recipe asking for another is refused (``candidates.reject``).
* ``keep`` says which of the candidates left is executed:
  - ``first`` (default): the first one drawn (without rejection, the plain sampler's chunk);
  - ``likely``: the most likely under ``expert`` (an expert's name, or ``graph``: the recipe's composed ε̂
    itself, failure terms included) by its denoising error, a Monte Carlo estimate of the
    diffusion ELBO (−log p up to a constant): at ``noise_levels`` timesteps spread over the first half of the
    schedule, ‖ε_E(√ᾱ_t a + √(1−ᾱ_t) ξ_t, t, c) − ξ_t‖², with the same ξ_t for every candidate (common
    random numbers from a fixed stream, in antithetic pairs ±ξ_t: the choice stays deterministic and
    batch-independent, and the term linear in ξ_t, which would favour one side of a mode, cancels). It
    drops the samples that the composed sampler puts between the demonstrated modes;
  - ``farthest``: the one farthest from every recorded failure (a search that spreads its attempts, e.g.
    presses that cover the area the failures left);
  - ``coherent``: Bidirectional Decoding's backward coherence (Liu et al., ICLR 2025), a selector from the
    literature that needs no failure memory: the one closest to what the scene's previous chunk planned for
    the waypoints it did not execute, Σ_τ decay^τ ‖a_τ − ã_{p+τ}‖² over the L − p overlapping waypoints in
    the normalized action space (:func:`backward_coherence`; ``decay`` 0.5 by default, BID's). It needs
    chunks that overlap (L > p); a scene's first chunk keeps the first candidate. BID's forward contrast
    (against a weaker policy's samples) is not implemented.
* When every candidate repeats a failure, the one farthest from the memory is kept.
* ``when: after_failure`` (default) draws K only for scenes that have recorded a failure (the others draw
  one chunk, as without candidates); ``when: always`` for every chunk.

Recipe: ``candidates: {count: 8, reject: true, keep: likely, expert: state, noise_levels: 5, when: always}``
(and optionally ``delta_z``).

It uses nothing CCDP's recovery synthesis does not already use (z and δ_z; no region labels, unlike DP*'s
partition). Noise: scene b's K candidates are drawn one after the other from scene b's own generator, so
a scene's chunks still depend only on its own episode, not on the batch it is evaluated in.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torch import nn

from ccdp import keys
from ccdp.config.schema import GRAPH_EXPERT  # noqa: F401 (re-exported: the recipe's vocabulary)
from ccdp.experts import Normalizer

RANK_NOISE_SEED = 12345  # the fixed stream of the ranking's ξ_t
WHEN = ("after_failure", "always")
KEEP = ("first", "likely", "farthest", "coherent")
#: keep: coherent's default weight per overlapping waypoint (BID's)
COHERENCE_DECAY = 0.5


def backward_coherence(chunks: torch.Tensor, previous: torch.Tensor, execute: int, decay: float) -> torch.Tensor:
    """BID's backward criterion [R] (lower = more coherent): Σ_τ decay^τ ‖chunks[:, τ] − previous[:, execute + τ]‖²
    over τ < L − ``execute``, for chunks [R, L, d_a] and the previous chunks [R, L, d_a] of their scenes."""
    overlap = chunks.shape[1] - int(execute)
    weights = float(decay) ** torch.arange(overlap, dtype=chunks.dtype, device=chunks.device)
    return ((chunks[:, :overlap] - previous[:, execute:]).square().sum(-1) * weights).sum(-1)


class DenoisingRank(nn.Module):
    """Scores chunks by an expert's denoising error (lower = more likely under the expert).

    Args:
        expert: a TensorDictModule reading ``keys.NOISY_ACTION``, ``keys.TIMESTEP`` and its conditions, writing
            ``keys.EPS``.
        alphas_cumprod: ᾱ_t [T] of the expert's noise schedule.
        noise_levels: how many timesteps, evenly over [0.05 T, 0.5 T].
    """

    def __init__(self, expert: nn.Module, alphas_cumprod: torch.Tensor, noise_levels: int = 5):
        super().__init__()
        self.expert = expert
        T = alphas_cumprod.shape[0]
        steps = torch.linspace(0.05 * T, 0.5 * T, noise_levels).round().long().clamp(0, T - 1)
        self.register_buffer("timesteps", steps)
        self.register_buffer("abar", alphas_cumprod[steps].float())

    @property
    def evaluations(self) -> int:
        """ε evaluations per ranked chunk: each noise level, in its antithetic pair."""
        return 2 * int(self.timesteps.shape[0])

    def forward(self, td: TensorDictBase, chunks: torch.Tensor) -> torch.Tensor:
        """Denoising error [R] of normalized ``chunks`` [R, L, d_a] at the conditions in ``td`` [R]."""
        R, levels = chunks.shape[0], self.timesteps.shape[0]
        generator = torch.Generator(device=chunks.device).manual_seed(RANK_NOISE_SEED)
        xi = torch.randn((levels, *chunks.shape[1:]), generator=generator, device=chunks.device, dtype=chunks.dtype)
        xi = torch.cat([xi, -xi])  # antithetic pairs: the error's term linear in ξ cancels between them
        J = 2 * levels
        shape = (J,) + (1,) * chunks.dim()  # broadcasts over [J, R, L, d_a]
        abar = self.abar.repeat(2).reshape(shape)
        noisy = abar.sqrt() * chunks.unsqueeze(0) + (1 - abar).sqrt() * xi.unsqueeze(1)  # [J, R, L, d_a]
        rows = td.expand(J, R).reshape(J * R).clone(False)
        rows[keys.NOISY_ACTION] = noisy.reshape(J * R, *chunks.shape[1:])
        rows[keys.TIMESTEP] = self.timesteps.repeat(2).repeat_interleave(R)
        eps = self.expert(rows)[keys.EPS].reshape(J, R, *chunks.shape[1:])
        return (eps - xi.unsqueeze(1)).square().flatten(2).sum(-1).mean(0)


class CandidateSelector(nn.Module):
    """Chooses one of K candidate chunks per scene (module docstring).

    Args:
        count: K.
        delta_z: the squared distance (normalized key-feature units) below which a chunk repeats a failure.
        feature_of: chunks [M, L, d_a] (env units) -> key features [M, d_z] (raw units, as the memory holds
            them); None: no rejection.
        feature_normalizer: the run's key-feature normalizer (the units of ``delta_z``).
        keep: ``first``, ``likely`` (needs ``rank``), ``farthest`` (needs ``feature_of``) or ``coherent``
            (:meth:`choose` takes each candidate's :func:`backward_coherence` as its ``errors``).
        decay: ``coherent``'s weight per overlapping waypoint.
        rank: the :class:`DenoisingRank` of ``keep="likely"``.
        when: ``after_failure`` or ``always``.
    """

    def __init__(self, count: int, delta_z: float, feature_of: Callable[[torch.Tensor], torch.Tensor] | None,
                 feature_normalizer: Normalizer, keep: str = "first", rank: DenoisingRank | None = None,
                 when: str = "after_failure", decay: float = COHERENCE_DECAY):
        super().__init__()
        if count < 1:
            raise ValueError(f"count must be at least 1, got {count}")
        if when not in WHEN or keep not in KEEP:
            raise ValueError(f"when must be one of {WHEN} and keep one of {KEEP}, got {when!r}, {keep!r}")
        if (keep == "likely") != (rank is not None) or (keep == "farthest" and feature_of is None):
            raise ValueError("keep='likely' takes a rank (and only it does); keep='farthest' needs feature_of")
        self.count, self.delta_z, self.when, self.keep = int(count), float(delta_z), when, keep
        self.feature_of = feature_of
        self.feature_normalizer = feature_normalizer
        self.rank = rank
        self.decay = float(decay)
        self.last_all_repeat: torch.Tensor | None = None  # bool [scenes]: every candidate repeated a failure

    def counts(self, mask: torch.Tensor) -> torch.Tensor:
        """long [scenes]: K, or 1 for a scene with no recorded failure (memory ``mask`` [scenes, M]) under
        ``when: after_failure``."""
        if self.when == "always":
            return torch.full(mask.shape[:1], self.count, dtype=torch.long, device=mask.device)
        return torch.where(mask.any(-1), self.count, 1).long()

    def nearest_failure(self, chunks: torch.Tensor, scene: torch.Tensor, failures: torch.Tensor,
                        mask: torch.Tensor) -> torch.Tensor:
        """[R]: each candidate's squared distance to its scene's nearest recorded failure (+inf: none)."""
        if self.feature_of is None:
            return torch.full(chunks.shape[:1], float("inf"), device=chunks.device)
        z = self.feature_normalizer.normalize(self.feature_of(chunks).to(failures.dtype))  # [R, d_z]
        recorded = self.feature_normalizer.normalize(failures)[scene]  # [R, M, d_z]
        distance = (z.unsqueeze(1) - recorded).square().sum(-1).masked_fill(~mask[scene], float("inf"))
        return distance.min(-1).values

    def choose(self, chunks: torch.Tensor, counts: torch.Tensor, failures: torch.Tensor, mask: torch.Tensor,
               errors: torch.Tensor | None = None) -> torch.Tensor:
        """The row of ``chunks`` [R, L, d_a] (env units) kept for each scene -> long [scenes].

        Scene b's candidates are the ``counts[b]`` contiguous rows from ``counts[:b].sum()``; ``failures``
        [scenes, M, d_z] and ``mask`` [scenes, M] are its memory (raw key features); ``errors`` [R], the
        ranking's denoising errors (``keep="likely"``) or backward coherence (``keep="coherent"``).
        """
        scene = torch.repeat_interleave(torch.arange(counts.numel(), device=counts.device), counts)
        nearest = self.nearest_failure(chunks, scene, failures, mask)
        start = counts.cumsum(0) - counts
        slot = torch.arange(int(counts.max()), device=counts.device)
        valid = slot < counts.unsqueeze(1)  # [scenes, K_max]
        rows = torch.minimum(start.unsqueeze(1) + slot, torch.as_tensor(chunks.shape[0] - 1))
        allowed = (nearest[rows] >= self.delta_z) & valid
        if self.keep in ("likely", "coherent"):
            preference = -errors[rows]
        elif self.keep == "farthest":
            preference = nearest[rows]
        else:
            preference = -slot.to(nearest.dtype).expand_as(allowed)
        best = preference.masked_fill(~allowed, -float("inf")).argmax(-1)  # the preferred allowed one (ties: first)
        farthest = nearest[rows].masked_fill(~valid, -float("inf")).argmax(-1)
        self.last_all_repeat = ~allowed.any(-1)
        return start + torch.where(allowed.any(-1), best, farthest)

    def __repr__(self) -> str:
        return (f"CandidateSelector(count={self.count}, reject={self.feature_of is not None}, keep={self.keep!r}, "
                f"when={self.when!r})")
