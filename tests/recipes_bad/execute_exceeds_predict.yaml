# expect: horizon.execute
task: reach2d
horizon: {history: 0, predict: 2, execute: 4}
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
