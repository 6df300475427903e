"""Failure memory and failure key features z(.) (paper §IV-B, §IV-C-1).

:class:`FailureMemory` is a TorchRL transform: whenever the env reports
``failure=True`` for a batch element, it appends the key feature z of the
failed attempt to ``("failures", "features")`` [B, N_max, d_z] and sets the
matching ``("failures", "mask")`` entry. The memory is cleared per element at
reset. When an element has recorded N_max failures, the oldest is dropped
(a documented policy, not a crash). A step whose sample diverged (the policy
writes ``diverged=True``) is never recorded as a failure: the failure says
nothing about the action distribution then.

Key features are functions ``z(step) -> [B, d_z]`` of one transition: the
root tensordict (what the policy wrote) and the ``next`` tensordict (what the
env reported). Three are built in, as in the paper:

- ``action``: the failed action chunk a^f (the policy's predicted chunk,
  flattened, in env units);
- ``final_state``: the state the attempt reached x^f_T (env units);
- ``primitive``: the one-hot primitive label the env reports;

plus ``region``, the one-hot region that DP*'s selector chose (DP* only).

What is recorded is a per-task rule (``TaskEnv.memory_records``): ``failure``
records failed attempts (the paper's recovery), ``subgoal`` records the
attempts that reached a sub-goal (bartender: a filled cup is something to
avoid afterwards). The memory lives for the whole episode, across its
sub-goals.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import Transform

from ccdp import keys
from ccdp.tasks.key_features import key_feature


def _device_of(td: TensorDictBase) -> torch.device | None:
    """A tensordict's device, or that of its first leaf when it has none (None for an empty one)."""
    if td.device is not None:
        return td.device
    return next((v.device for v in td.values(True, True)), None)


class FailureMemory(Transform):
    """Records the key feature of every failed attempt, per batch element (see module docstring).

    Args:
        feature: the name of a registered key feature.
        feature_dim: d_z, its flat size.
        max_failures: N_max; past it the oldest failure is dropped.
        records: ``"failure"`` (failed attempts) or ``"subgoal"`` (attempts that reached a sub-goal).
    """

    RECORDS = {"failure": keys.FAILURE, "subgoal": keys.SUBGOAL_REACHED}

    def __init__(self, feature: str, feature_dim: int, max_failures: int = 32, records: str = "failure"):
        super().__init__(in_keys=[], out_keys=[keys.FAILURE_FEATURES, keys.FAILURE_MASK])
        if records not in self.RECORDS:
            raise ValueError(f"records must be one of {sorted(self.RECORDS)}, got {records!r}")
        self.records = records
        self.feature = feature
        self.feature_fn = key_feature(feature)
        self.feature_dim = int(feature_dim)
        self.max_failures = int(max_failures)
        self._features: torch.Tensor | None = None
        self._mask: torch.Tensor | None = None

    # The memory lives in the transform, like the physics lives in the env, on the device of the tensordicts
    # it is given (the env's in a rollout, the policy's in deployment): it follows them there.
    def _ensure(self, batch: int, device: torch.device | str | None = None) -> None:
        if device is None:
            device = self._features.device if self._features is not None else torch.device("cpu")
        device = torch.device(device)
        if self._features is None or self._features.shape[0] != batch:
            self._features = torch.zeros(batch, self.max_failures, self.feature_dim, device=device)
            self._mask = torch.zeros(batch, self.max_failures, dtype=torch.bool, device=device)
        elif self._features.device != device:
            self._features, self._mask = self._features.to(device), self._mask.to(device)

    def _write(self, td: TensorDictBase) -> TensorDictBase:
        td.set(keys.FAILURE_FEATURES, self._features.clone())
        td.set(keys.FAILURE_MASK, self._mask.clone())
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size[0]
        self._ensure(batch, _device_of(tensordict_reset))
        reset = None
        if tensordict is not None:
            reset = tensordict.get("_reset", None)
        reset = (torch.ones(batch, dtype=torch.bool) if reset is None else reset.reshape(batch).bool()).to(self._mask.device)
        self._features[reset] = 0.0
        self._mask[reset] = False
        return self._write(tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        batch = next_tensordict.batch_size[0]
        failed = next_tensordict[self.RECORDS[self.records]].reshape(batch).bool()
        self._ensure(batch, failed.device)
        diverged = tensordict.get(keys.DIVERGED, None)
        if diverged is not None:
            failed = failed & ~diverged.reshape(batch).bool()
        if failed.any():
            z = self.feature_fn(tensordict, next_tensordict).reshape(batch, -1).to(self._features)
            self.record(failed, z)
        return self._write(next_tensordict)

    def clear(self) -> None:
        """Forget every recorded entry of every batch row."""
        self._features = self._mask = None

    def recorded_batch(self) -> int | None:
        """The batch size of the recorded failures, or None while none is recorded."""
        if self._mask is None or not bool(self._mask.any()):
            return None
        return int(self._mask.shape[0])

    def fill(self, td: TensorDictBase) -> TensorDictBase:
        """Write the memory (sized for ``td``'s batch, on its device) into ``td``."""
        self._ensure(td.batch_size[0], _device_of(td))
        return self._write(td)

    def record(self, failed: torch.Tensor, z: torch.Tensor) -> None:
        """Append ``z[b]`` for every ``b`` with ``failed[b]``; a full memory drops its oldest entry (on ``z``'s
        device)."""
        self._ensure(failed.shape[0], z.device)
        failed, z = failed.to(z.device), z.to(self._features.dtype)
        full = self._mask.all(dim=1) & failed
        if full.any():  # drop oldest: shift left by one
            self._features[full] = torch.roll(self._features[full], -1, dims=1)
            self._mask[full] = torch.roll(self._mask[full], -1, dims=1)
            self._mask[full, -1] = False
        slot = self._mask.sum(dim=1).clamp(max=self.max_failures - 1)
        rows = torch.nonzero(failed).flatten()
        self._features[rows, slot[rows]] = z[rows]
        self._mask[rows, slot[rows]] = True

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        B = observation_spec.shape
        observation_spec[keys.FAILURES] = Composite(
            features=Unbounded(shape=(*B, self.max_failures, self.feature_dim)),
            mask=Binary(n=self.max_failures, shape=(*B, self.max_failures), dtype=torch.bool),
            shape=B,
        )
        return observation_spec
