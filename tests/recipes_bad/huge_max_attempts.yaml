# expect: eval.max_attempts
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
eval: {max_attempts: 100000000}
