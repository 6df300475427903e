# expect: line 5
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy: other
