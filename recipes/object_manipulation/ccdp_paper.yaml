# The paper's plain composition (one recovery term per failure), kept beside the default ccdp.yaml.
# CCDP on object_manipulation: ε̂ = prior + w_s·(state − prior) + Σ_failures w_z·(recovery(z_i) − prior)
# Key feature z = the executed primitive (one-hot); synthesized chunks are labelled by the task's own
# classifier (ObjectManipulation.classify_primitive). The recovery expert learns to sample another
# primitive than z^f, keeping the demonstrated frequencies among the others (so the order survives).
# p = 8 (see _base.yaml). No history term: with p = 8 every attempt starts at the rest state with the
# history at rest (the env restarts it after a failure), so h is constant in every demonstration and a
# history expert only repeats the state expert (the paper's w_h after a failure is 0 anyway).
extends: _base.yaml
method: ccdp_paper
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [256, 512, 1024]
    residual: prior
    zero_init: true
    train: {steps: 3000}
    data: {source: recovery, feature: primitive, delta_z: 0.5, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: primitive, delta_z: 0.5, max_failures: 4}
quick:
  experts:   # SiLU at quick size: a training step costs 0.55-0.8x Mish's on the CPU, val unchanged (docs/results/history.md)
    prior: {activation: silu}
    state: {activation: silu}
    recovery:
      activation: silu
      train: {steps: 1500}
      data: {states: 60, actions_per_state: 40}
