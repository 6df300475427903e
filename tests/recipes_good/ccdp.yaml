# CCDP on reach2d with separately trained experts (tiny sizes for tests).
task: reach2d
seed: 0
horizon: {history: 0, predict: 1, execute: 1}
experts:
  prior: {type: mlp, conditions: [], hidden: [32, 32]}
  state: {type: mlp, conditions: [observation], hidden: [32, 32]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [32, 32]
    data: {source: recovery, delta_z: 0.3, states: 50, actions_per_state: 8}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 2.0}
sampler: {type: ddim, steps: 5}
train: {epochs: 5}
eval: {episodes: 10}
quick:
  train: {epochs: 1, batch_size: 64}
  eval: {episodes: 4}
