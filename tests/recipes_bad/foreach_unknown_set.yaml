# expect: graph.terms[0].foreach
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [failure]}
graph:
  base: prior
  terms:
    - {expert: recovery, foreach: successes}
