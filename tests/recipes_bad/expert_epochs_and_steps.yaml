# expect: experts.policy.train.epochs
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation], hidden: [8], train: {epochs: 3, steps: 10}}
graph: policy
