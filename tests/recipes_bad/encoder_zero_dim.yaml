# expect: failures.encoder.dim
task: reach2d
failures: {feature: learned, encoder: {dim: 0}}
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [failure]}
graph: {base: prior, terms: [{expert: recovery, foreach: failures}]}
