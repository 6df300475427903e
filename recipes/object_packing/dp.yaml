# DP on object_packing (paper §V-D): one diffusion policy on the observation (gripper and current cube);
# failures are ignored. The demonstrations prefer nearer baskets only by frequency (0.6 / 0.3 / 0.1), and
# the fills are not observed, so DP keeps returning to full baskets.
extends: _base.yaml
method: dp
experts:
  policy: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
graph: policy
