# DP* on a Meta-World task: the policy is also conditioned on the cell of a grid over the goal range that holds
# the demonstrated goal (the task's goal_bins); after a failure the selector picks, uniformly, a cell that has
# not failed yet.
method: dp_star
experts:
  policy: {type: mlp, conditions: [observation, region], hidden: [256, 256, 256]}
graph: policy
failures: {feature: region}
selector: {type: region, regions: labels, mode: uniform}
