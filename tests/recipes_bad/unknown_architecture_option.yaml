# expect: experts.policy.hiden
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation], hiden: [64, 64]}
graph: policy
