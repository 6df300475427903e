# expect: candidates.reject
# (door opening has no model of where a chunk leaves the door: final_state needs the physics)
task: door_opening
horizon: {history: 0, predict: 8, execute: 8}
failures: {feature: final_state, delta_z: 0.3}
candidates: {count: 8}
experts:
  prior: {type: mlp, conditions: []}
  recovery: {type: mlp, conditions: [failure]}
graph: {base: prior, terms: [{expert: recovery, foreach: failures}]}
