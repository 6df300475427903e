# expect: failures.encoder
task: reach2d
failures: {feature: action, encoder: {dim: 3}}
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [failure]}
graph: {base: prior, terms: [{expert: recovery, foreach: failures}]}
