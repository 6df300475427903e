# expect: quick.train.epochs
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
quick:
  train: {epochs: 0}
