# expect: experts.policy.hidden[1]
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation], hidden: [256, 1000000000000]}
graph: policy
