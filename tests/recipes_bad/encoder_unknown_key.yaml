# expect: failures.encoder.width
task: reach2d
failures: {feature: learned, encoder: {width: 64}}
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [failure]}
graph: {base: prior, terms: [{expert: recovery, foreach: failures}]}
