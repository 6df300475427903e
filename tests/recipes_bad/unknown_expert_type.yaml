# expect: experts.state.type
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: transformer9000, conditions: [observation]}
graph: {base: prior, terms: [state]}
