# expect: experts.state.residual
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation], residual: prior}
graph: {base: prior, terms: [state]}
