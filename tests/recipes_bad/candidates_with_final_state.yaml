# expect: candidates.reject
task: object_packing
horizon: {history: 0, predict: 8, execute: 8}
failures: {feature: final_state, delta_z: 0.3}
candidates: {count: 8}
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [failure]}
graph: {base: prior, terms: [{expert: recovery, foreach: failures}]}
