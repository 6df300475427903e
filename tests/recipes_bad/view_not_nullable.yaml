# expect: experts.prior.from
# net is trained without condition dropout, so its observation condition cannot be nulled.
task: reach2d
experts:
  net: {type: mlp, conditions: [observation]}
  prior: {from: net, conditions: []}
graph: {base: prior, terms: [net]}
