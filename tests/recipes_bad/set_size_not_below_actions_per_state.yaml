# expect: experts.recovery.data.set_size
task: reach2d
failures: {feature: action, max_failures: 8}
experts:
  prior: {type: mlp, conditions: []}
  state: {type: mlp, conditions: [observation]}
  recovery:
    type: set_mlp
    conditions: [failure_set]
    data: {source: recovery, states: 10, actions_per_state: 6, set_size: 8}
graph: {base: prior, terms: [{expert: state}, {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}]}
