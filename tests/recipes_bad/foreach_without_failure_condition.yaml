# expect: graph.terms[1].foreach
# a foreach over failures binds each z_i to a 'failure' condition; state has none.
task: reach2d
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation]}
graph:
  base: prior
  terms:
    - state
    - {expert: state, foreach: failures, weight: 2.0}
