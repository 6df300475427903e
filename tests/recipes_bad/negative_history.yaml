# expect: horizon.history
task: reach2d
horizon: {history: -1, predict: 1, execute: 1}
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
