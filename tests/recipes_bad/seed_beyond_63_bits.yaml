# expect: seed
task: reach2d
seed: 1180591620717411303424
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
