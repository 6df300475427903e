"""Synthesis of the recovery dataset R (paper §IV-C).

The demonstrations hold no failures, so the recovery expert ε_z(a | z^f) is
trained on pairs synthesized from the other experts:

1. sample ``states`` demonstration states x_s and, for each, ``actions_per_state``
   noisy copies x = x_s + ξ, ξ ~ N(0, σ² I) (σ = ``state_noise``, in the
   normalized observation space [-1, 1]);
2. draw one action at every noisy state from ε̄ = ε_a + w_s (ε_s − ε_a)
   (eq. 8; w_s ≤ 1 widens the spread; no history);
3. within each group, keep the ordered pairs (a^f, a) whose key features are
   far apart, ‖z(a) − z(a^f)‖² > δ_z, at states that are close,
   ‖x − x^f‖² < δ_x (eq. 6);
4. the recovery expert learns to produce ``a`` given z(a^f) (and x, if it is
   conditioned on the observation).

``mode: near`` (experimental, paper §VI "NOT operation") keeps the opposite
pairs, ‖z(a) − z(a^f)‖² < δ_z: an expert that samples *near* the failure,
to be composed with ``op: not``.

Units: δ_z compares key features after min-max normalization to [-1, 1],
as squared Euclidean distance over the flat feature. For z = action the range
is the action normalizer's (the env's action bounds); for other features it is
the feature's range over the demonstrations. δ_x likewise compares
observations normalized by their range over the demonstrations.

Key features of synthesized actions: ``action`` is the action chunk itself;
``final_state`` is looked up from the demonstrations (the final state of the
demonstration whose chunk is nearest to the synthesized one), so the synthesis
needs no model of the task; ``primitive`` is the one-hot label the task's own
deterministic classifier (``TaskEnv.classify_primitive(chunk)``, tested against
the primitive the physics executed) gives the chunk; ``learned`` is the code the
run's key encoder gives it (:mod:`ccdp.experts.key_encoder`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.composers import compose
from ccdp.diffusion import Sampler
from ccdp.errors import RecipeError
from ccdp.experts import Expert, Normalizer
from ccdp.experts.key_encoder import KeyEncoder
from ccdp.tasks.key_features import feature_normalizer, synthetic_key_feature

PAIR_MODES = ("far", "near")


def squared_distances(v: torch.Tensor) -> torch.Tensor:
    """``v`` [..., A, d] -> [..., A, A] exact squared Euclidean distances (``torch.cdist`` rounds)."""
    return (v.unsqueeze(-2) - v.unsqueeze(-3)).square().sum(-1)


def pair_mask(z: torch.Tensor, x: torch.Tensor, delta_z: float, delta_x: float, mode: str = "far") -> torch.Tensor:
    """Eq. 6 within groups: ``z`` [S, A, d_z], ``x`` [S, A, d_x] (normalized) -> mask [S, A_f, A] of kept pairs.

    ``mask[s, f, j]`` keeps (a^f = a_{s,f}, a = a_{s,j}) when ‖z_j − z_f‖² > δ_z (``mode="far"``; ``"near"``:
    ‖z_j − z_f‖² < δ_z) and ‖x_j − x_f‖² < δ_x. Both inequalities are strict; a sample is never paired with
    itself (j ≠ f).
    """
    if mode not in PAIR_MODES:
        raise RecipeError(f"pairing mode must be one of {', '.join(PAIR_MODES)}, got {mode!r}", key="data.mode")
    dz, dx = squared_distances(z), squared_distances(x)
    apart = dz > delta_z if mode == "far" else dz < delta_z
    itself = torch.eye(z.shape[-2], dtype=torch.bool, device=z.device)
    return apart & (dx < delta_x) & ~itself


@torch.no_grad()
def candidate_actions(experts: dict[str, Expert], spec: dict, demos: TensorDict, *, feature: str,
               action_normalizer: Normalizer, observation_normalizer: Normalizer, sampler: Sampler,
               action_shape: tuple[int, int], generator: torch.Generator, batch_size: int = 4096,
               task: str | None = None, encoder: KeyEncoder | None = None):
    """Steps 1–2 of the synthesis: ``states`` groups of ``actions_per_state`` actions drawn at noisy copies of
    demonstration states from ε̄ = ε_a + w_s (ε_s − ε_a). Returns (a normalized [S·A, L, d_a], x normalized
    [S, A, d_x], x env units [S·A, d_x], z env units [S·A, d_z], z normalized [S, A, d_z])."""
    S, A = int(spec["states"]), int(spec["actions_per_state"])
    prior, state = spec["prior"], spec["state"]
    eps_bar = compose({"base": prior, "terms": [{"expert": state, "weight": float(spec["w_s"])}]},
                      {prior: experts[prior], state: experts[state]})

    pick = torch.randint(demos.batch_size[0], (S,), generator=generator)
    x_s = observation_normalizer.normalize(demos[keys.OBSERVATION][pick])  # [S, d_x]
    noise = torch.randn(S, A, x_s.shape[-1], generator=generator) * float(spec["state_noise"])
    x_norm = x_s.unsqueeze(1) + noise  # [S, A, d_x]
    x_raw = observation_normalizer.unnormalize(x_norm).reshape(S * A, -1)

    actions = []
    for start in range(0, S * A, batch_size):
        obs = x_raw[start:start + batch_size]
        td = TensorDict({keys.OBSERVATION: obs}, batch_size=[obs.shape[0]])
        actions.append(sampler.sample(eps_bar, td, action_shape, generator=generator))
    a_norm = torch.cat(actions)  # [S*A, L, d_a]
    a_raw = action_normalizer.unnormalize(a_norm)

    z_raw = synthetic_key_feature(feature, a_raw, demos, task, encoder)  # [S*A, d_z]
    z_norm = feature_normalizer(feature, demos, action_normalizer, task, encoder).normalize(z_raw).reshape(S, A, -1)
    return a_norm, x_norm, x_raw, z_raw, z_norm


@torch.no_grad()
def synthesize(
    experts: dict[str, Expert],
    spec: dict,
    demos: TensorDict,
    *,
    feature: str,
    action_normalizer: Normalizer,
    observation_normalizer: Normalizer,
    sampler: Sampler,
    action_shape: tuple[int, int],
    generator: torch.Generator,
    batch_size: int = 4096,
    max_pairs: int = 200_000,
    task: str | None = None,
    encoder: KeyEncoder | None = None,
) -> tuple[TensorDict, dict]:
    """Build R for one recovery expert. ``spec`` is its ``data`` entry; returns (rows, statistics).

    Rows: ``failure`` = z(a^f) (env units), ``observation`` = x, ``action`` = a (normalized).
    """
    S, A = int(spec["states"]), int(spec["actions_per_state"])
    if int(spec.get("set_size") or 0) > 0:
        return synthesize_sets(experts, spec, demos, feature=feature, action_normalizer=action_normalizer,
                               observation_normalizer=observation_normalizer, sampler=sampler,
                               action_shape=action_shape, generator=generator, batch_size=batch_size,
                               max_pairs=max_pairs, task=task, encoder=encoder)
    a_norm, x_norm, x_raw, z_raw, z_norm = candidate_actions(experts, spec, demos, feature=feature,
                                                      action_normalizer=action_normalizer,
                                                      observation_normalizer=observation_normalizer, sampler=sampler,
                                                      action_shape=action_shape, generator=generator,
                                                      batch_size=batch_size, task=task, encoder=encoder)
    mode = spec.get("mode", "far")
    keep = pair_mask(z_norm, x_norm, float(spec["delta_z"]), float(spec["delta_x"]), mode)
    s_idx, f_idx, j_idx = torch.nonzero(keep, as_tuple=True)
    pair_count = S * A * (A - 1)
    if s_idx.numel() > max_pairs:
        sub = torch.randperm(s_idx.numel(), generator=generator)[:max_pairs]
        s_idx, f_idx, j_idx = s_idx[sub], f_idx[sub], j_idx[sub]
    flat_f, flat_j = s_idx * A + f_idx, s_idx * A + j_idx
    rows = TensorDict({
        keys.FAILURE_CONDITION: z_raw[flat_f],
        keys.OBSERVATION: x_raw[flat_j],
        "action": a_norm[flat_j],
    }, batch_size=[flat_f.numel()])
    stats = {
        "states": S, "actions_per_state": A, "candidate_pairs": pair_count,
        "kept_pairs": int(keep.sum()), "kept_fraction": float(keep.sum()) / max(pair_count, 1),
        "rows": rows.batch_size[0], "delta_z": float(spec["delta_z"]), "delta_x": float(spec["delta_x"]),
        "w_s": float(spec["w_s"]), "feature": feature, "mode": mode,
        "mean_pair_distance": float(squared_distances(z_norm)[keep].mean()) if keep.any() else 0.0,
    }
    if rows.batch_size[0] == 0:
        relation = "further apart than" if mode == "far" else "closer than"
        fix = "lower delta_z" if mode == "far" else "raise delta_z"
        raise RecipeError(f"the recovery dataset is empty: no pair at close states (delta_x={spec['delta_x']}) is "
                          f"{relation} delta_z={spec['delta_z']} ({fix}, or raise w_s / actions_per_state)",
                          key="data.delta_z")
    return rows, stats


@torch.no_grad()
def hole_ratio(recovery: Expert, prior: Expert, failures: torch.Tensor, *, feature: str, demos: TensorDict,
               delta_z: float, action_normalizer: Normalizer, sampler: Sampler, action_shape: tuple[int, int],
               generator: torch.Generator, observations: torch.Tensor | None = None, task: str | None = None,
               mask: torch.Tensor | None = None, encoder: KeyEncoder | None = None) -> dict:
    """Does ε_z(a | z^f) avoid z^f? The share of its samples within δ_z of z^f, relative to the prior's.

    1.0 means no hole was learned; 0 means the recovery expert never samples near the failure. With ``mask``
    (a set-conditioned expert), ``failures`` are sets [n, slots, d_z] and "near" means within δ_z of any member.
    """
    n = failures.shape[0]
    if mask is None:
        td = TensorDict({keys.FAILURE_CONDITION: failures}, batch_size=[n])
        members, filled = failures.unsqueeze(1), torch.ones(n, 1, dtype=torch.bool)
    else:
        td = TensorDict({keys.FAILURE_FEATURES: failures, keys.FAILURE_MASK: mask}, batch_size=[n])
        members, filled = failures, mask
    if observations is not None:
        td[keys.OBSERVATION] = observations
    norm = feature_normalizer(feature, demos, action_normalizer, task, encoder)
    z_f = norm.normalize(members)  # [n, slots, d_z]

    def near_share(expert: Expert) -> float:
        chunks = action_normalizer.unnormalize(sampler.sample(expert, td.clone(), action_shape, generator=generator))
        z = norm.normalize(synthetic_key_feature(feature, chunks, demos, task, encoder))
        near = ((z.unsqueeze(1) - z_f).square().sum(-1) < delta_z) & filled
        return float(near.any(-1).float().mean())

    near_recovery, near_prior = near_share(recovery), near_share(prior)
    return {"near_failure_recovery": near_recovery, "near_failure_prior": near_prior,
            "hole_ratio": near_recovery / near_prior if near_prior > 0 else None, "samples": n}


@torch.no_grad()
def synthesize_sets(experts: dict[str, Expert], spec: dict, demos: TensorDict, *, feature: str,
                    action_normalizer: Normalizer, observation_normalizer: Normalizer, sampler: Sampler,
                    action_shape: tuple[int, int], generator: torch.Generator, batch_size: int = 4096,
                    max_pairs: int = 200_000, task: str | None = None,
                    encoder: KeyEncoder | None = None) -> tuple[TensorDict, dict]:
    """R for a set-conditioned recovery expert (:mod:`ccdp.experts.set_recovery`).

    Within each state group, ``sets_per_state`` sets of k ~ U{1 … set_size} of the group's actions play the
    recorded failures; every other action of the group that is further than δ_z from *every* member (at a
    state closer than δ_x to every member) is a row: ``failure_set`` = the members' z (env units, padded with
    zeros to ``slots``), ``failure_set_mask``, ``observation`` = x, ``action`` = a (normalized).
    """
    S, A = int(spec["states"]), int(spec["actions_per_state"])
    K, T, slots = int(spec["set_size"]), int(spec["sets_per_state"]), int(spec["slots"])
    a_norm, x_norm, x_raw, z_raw, z_norm = candidate_actions(
        experts, spec, demos, feature=feature, action_normalizer=action_normalizer,
        observation_normalizer=observation_normalizer, sampler=sampler, action_shape=action_shape,
        generator=generator, batch_size=batch_size, task=task, encoder=encoder)
    far = squared_distances(z_norm) > float(spec["delta_z"])  # [S, A, A]
    close = squared_distances(x_norm) < float(spec["delta_x"])
    order = torch.rand(S, T, A, generator=generator).argsort(-1)  # a random order of each group's actions
    sizes = torch.randint(1, K + 1, (S, T), generator=generator)
    rank = torch.arange(A).expand(S, T, A)
    member = torch.zeros(S, T, A, dtype=torch.bool).scatter_(-1, order, rank < sizes.unsqueeze(-1))
    ok = (far & close).unsqueeze(1)  # [S, 1, A_f, A]: action j is a valid answer to member f
    keep = (ok | ~member.unsqueeze(-1)).all(dim=2) & ~member  # [S, T, A]: valid for every member, not one
    s_idx, t_idx, j_idx = torch.nonzero(keep, as_tuple=True)
    if s_idx.numel() > max_pairs:
        sub = torch.randperm(s_idx.numel(), generator=generator)[:max_pairs]
        s_idx, t_idx, j_idx = s_idx[sub], t_idx[sub], j_idx[sub]
    # the members of each kept row's set, in the set's random order, padded to `slots`
    slot_of = order[s_idx, t_idx, :K]  # [M, K] the first K actions in the set's order
    filled = torch.arange(K).expand(s_idx.numel(), K) < sizes[s_idx, t_idx].unsqueeze(-1)
    d_z = z_raw.shape[-1]
    features = torch.zeros(s_idx.numel(), slots, d_z, dtype=z_raw.dtype)
    features[:, :K] = z_raw.reshape(S, A, d_z)[s_idx.unsqueeze(-1), slot_of] * filled.unsqueeze(-1)
    mask = torch.zeros(s_idx.numel(), slots, dtype=torch.bool)
    mask[:, :K] = filled
    flat_j = s_idx * A + j_idx
    rows = TensorDict({keys.FAILURE_FEATURES: features, keys.FAILURE_MASK: mask,
                       keys.OBSERVATION: x_raw[flat_j], "action": a_norm[flat_j]}, batch_size=[flat_j.numel()])
    candidates_count = int((~member).sum())
    stats = {"states": S, "actions_per_state": A, "set_size": K, "sets_per_state": T, "candidate_rows": candidates_count,
             "rows": rows.batch_size[0], "kept_fraction": float(keep.sum()) / max(candidates_count, 1),
             "mean_set_size": float(sizes.float().mean()), "delta_z": float(spec["delta_z"]),
             "delta_x": float(spec["delta_x"]), "w_s": float(spec["w_s"]), "feature": feature, "mode": "far"}
    if rows.batch_size[0] == 0:
        raise RecipeError(f"the set recovery dataset is empty: no action is further than delta_z={spec['delta_z']} "
                          "from every member of a set (lower delta_z or set_size)", key="data.delta_z")
    return rows, stats
