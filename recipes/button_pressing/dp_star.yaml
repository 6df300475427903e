# DP* on button_pressing (paper §V-B): the search square is binned into a 5 x 5 grid; one expert
# is conditioned on [observation, region] (the region of each demonstrated target); at test time
# a selector picks, uniformly, a bin that has not failed yet and the expert samples a target in it.
# 5 x 5: a bin (0.2 x 0.2) is about the press footprint (a disc of radius 0.125, diameter 0.25),
# so one press covers most of its bin, and 25 bins fit in the 30-press budget (36 bins of k = 6 do
# not).
extends: _base.yaml
method: dp_star
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [256, 256, 256]}
graph: policy
failures: {feature: region, delta_z: 0.16}   # delta_z: only for measuring repeat_failure_rate (in action space)
selector: {type: region, regions: grid, bins: [5, 5], mode: uniform}
quick:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
  experts:
    policy: {activation: silu}
