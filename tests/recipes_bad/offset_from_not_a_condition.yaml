# expect: experts.state.offset_from
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation], offset_from: failure}
graph: {base: prior, terms: [state]}
