"""The scripted demonstrator as a policy: privileged, and only ever successful."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase

from ccdp import keys
from ccdp.tasks.base import TaskEnv


class ScriptedDemonstrator:
    """A TorchRL-compatible policy (``td -> td``) that asks the task's demonstrator for each scene.

    Writes ``action_chunk`` [B, L, d_a] (what a policy would predict), ``action``
    [B, p, d_a] (its executed part) and ``mode`` [B] (the demonstrator's label).
    """

    def __init__(self, env: TaskEnv):
        self.env = env

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        env = self.env
        demos = [env.demonstrate(i, env.predict_len) for i in range(env.batch_size[0])]
        chunk = torch.as_tensor(np.stack([d.chunk for d in demos]), dtype=torch.float32)
        td[keys.ACTION_CHUNK] = chunk
        td[keys.ACTION] = chunk[:, : env.execute_len].clone()
        td[keys.MODE] = torch.as_tensor([d.mode for d in demos], dtype=torch.long)
        return td
