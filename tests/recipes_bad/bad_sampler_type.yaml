# expect: sampler.type
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
sampler: {type: lms}
