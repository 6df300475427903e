# expect: experts.prior.from
task: reach2d
experts:
  prior: {from: network, conditions: []}
  state: {type: mlp, conditions: [observation], condition_dropout: 0.2}
graph: {base: prior, terms: [state]}
