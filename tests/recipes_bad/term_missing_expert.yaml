# expect: graph.terms[1].expert
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation]}
graph:
  base: prior
  terms:
    - {expert: state}
    - {expert: recovery, foreach: failures}
