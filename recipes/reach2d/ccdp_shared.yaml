# CCDP on reach2d with ONE shared denoiser (classifier-free-guidance style): the prior, state and recovery
# experts are views of a network trained with condition dropout on the demonstrations and then on
# demonstrations + synthesized recovery pairs; ε_recovery − ε_prior then carries no between-network error.
extends: _base.yaml
method: ccdp_shared
experts:
  net:
    type: mlp
    conditions: [observation, failure]
    condition_dropout: 0.2
    hidden: [128, 128, 128]
    data:
      - {source: demos}
      - {source: recovery, feature: action, delta_z: 0.3, delta_x: 0.05,
         states: 200, actions_per_state: 20, w_s: 0.8, state_noise: 0.01}
  prior: {from: net, conditions: []}
  state: {from: net, conditions: [observation]}
  recovery: {from: net, conditions: [failure]}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: action, delta_z: 0.3, max_failures: 8}
train: {steps: 3000}
quick:
  demos: {}   # merges nothing: places train after demos in the quick section
  train: {steps: 2000}
