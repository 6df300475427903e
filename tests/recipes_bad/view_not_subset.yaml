# expect: experts.recovery.conditions[0]
task: reach2d
experts:
  net: {type: mlp, conditions: [observation], condition_dropout: 0.2}
  prior: {from: net, conditions: []}
  recovery: {from: net, conditions: [failure]}
graph: {base: prior, terms: [{expert: recovery, foreach: failures}]}
