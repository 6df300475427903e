# expect: trian
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation]}
graph: policy
trian: {epochs: 3}
