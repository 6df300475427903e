# expect: experts.inner.from
task: reach2d
experts:
  net: {type: mlp, conditions: [observation, failure], condition_dropout: 0.2}
  state: {from: net, conditions: [observation]}
  inner: {from: state, conditions: []}
graph: {base: inner, terms: [state]}
