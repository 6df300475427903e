# expect: train.lr
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
train: {lr: fast}
