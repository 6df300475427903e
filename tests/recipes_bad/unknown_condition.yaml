# expect: experts.state.conditions[0]
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [velocity]}
graph: {base: prior, terms: [state]}
