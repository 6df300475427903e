# CCDP with one shared network trained with condition dropout; prior, state and recovery are views of it.
task: reach2d
experts:
  net:
    type: mlp
    conditions: [observation, failure]
    condition_dropout: 0.2
    hidden: [32, 32]
    data: [{source: demos}, {source: recovery, delta_z: 0.3}]
  prior: {from: net, conditions: []}
  state: {from: net, conditions: [observation]}
  recovery: {from: net, conditions: [failure]}
graph:
  base: prior
  terms:
    - state
    - {expert: recovery, foreach: failures, weight: 1.0, reduce: mean}
train: {epochs: 3, lr: 3.0e-4}
eval: {episodes: "${train.epochs}"}
