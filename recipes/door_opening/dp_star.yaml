# DP* on door_opening: the policy is also conditioned on the demonstrator's mechanism label (the region);
# after a failure the selector picks, uniformly, a mechanism that has not failed yet.
extends: _base.yaml
method: dp_star
experts:
  policy: {type: mlp, conditions: [observation, history, region], hidden: [256, 512, 1024]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
