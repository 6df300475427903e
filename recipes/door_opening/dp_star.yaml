# DP* on door_opening: the policy is also conditioned on the demonstrator's mechanism label (the region);
# after a failure the selector picks, uniformly, a mechanism that has not failed yet.
extends: _base.yaml
method: dp_star
experts:
  policy: {type: mlp, conditions: [observation, history, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    policy: {activation: silu}
