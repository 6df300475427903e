# expect: experts.state.conditions[1]
# horizon.history is 0, so the task provides no history condition.
task: reach2d
horizon: {history: 0, predict: 1}
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation, history]}
graph: {base: prior, terms: [state]}
