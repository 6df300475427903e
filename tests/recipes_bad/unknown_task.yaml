# expect: task
task: reach3d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
