# DP*: one expert conditioned on the demonstrator's mode label; the selector picks a label not yet failed.
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [32]}
graph: policy
selector: {type: region, regions: labels, mode: frequency}
