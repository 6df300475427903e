# DP* on object_manipulation: the policy is also conditioned on the demonstrator's primitive label (the
# region); after a failure the selector picks, uniformly, a primitive that has not failed yet, so it
# loses the demonstrated order (one-arm before two-arm before push). p = 8: see _base.yaml.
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
