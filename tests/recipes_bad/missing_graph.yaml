# expect: graph
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
