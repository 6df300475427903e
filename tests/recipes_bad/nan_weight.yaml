# expect: graph.terms[0].weight
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation]}
graph:
  base: prior
  terms:
    - {expert: state, weight: .nan}
