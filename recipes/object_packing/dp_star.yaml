# DP* on object_packing: the policy is also conditioned on the demonstrator's basket label (the region);
# after a failure the selector picks, uniformly, a basket that has not failed yet (so it loses the
# demonstrated preference for near baskets: the implicit objective drops towards 1/3 per placement).
extends: _base.yaml
method: dp_star
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [256, 512, 1024]}
graph: policy
quick:   # a small temporal UNet, as every OP expert at quick size (dp.yaml)
  experts: {policy: {type: unet, conditions: [observation, region], down_dims: [32, 64], kernel_size: 3, activation: silu}}
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
