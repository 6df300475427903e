# expect: graph.terms[1].weight
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation]}
  recovery: {type: mlp, conditions: [failure], data: {source: recovery}}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: abc}
