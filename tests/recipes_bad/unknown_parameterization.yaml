# expect: experts.policy.parameterization
task: reach2d
experts:
  policy: {type: mlp, conditions: [observation], parameterization: score}
graph: policy
