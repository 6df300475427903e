# DP on reach2d: one diffusion policy on the state; failures are ignored.
extends: _base.yaml
method: dp
experts:
  policy: {type: mlp, conditions: [observation], hidden: [128, 128, 128]}
graph: policy
