# expect: experts.policy.conditions[1]
# mode labels reach an expert only through a DP* selector.
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation, region]}
graph: policy
