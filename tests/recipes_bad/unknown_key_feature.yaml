# expect: failures.feature
task: reach2d
failures: {feature: joint_torque}
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [failure]}
graph: {base: prior, terms: [{expert: recovery, foreach: failures}]}
