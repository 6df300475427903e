# DP* on reach2d: the policy is conditioned on the demonstrator's goal label (the region);
# after a failure a selector picks, at random, a goal that has not failed yet.
extends: _base.yaml
method: dp_star
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [128, 128, 128]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
