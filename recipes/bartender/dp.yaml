# DP on bartender (paper §V-E): one diffusion policy on [observation, history]. The fills are not observed;
# the H = 2 history shows only where the last pour went.
extends: _base.yaml
method: dp
experts:
  policy: {type: mlp, conditions: [observation, history], hidden: [256, 512, 1024]}
graph: policy
quick:
  demos: {}   # merges nothing: places experts after demos in the quick section; SiLU, as every quick expert
  experts: {policy: {hidden: [256, 256, 256], activation: silu}}
