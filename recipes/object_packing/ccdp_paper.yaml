# The paper's plain composition on object_packing, kept beside the default ccdp.yaml (which adds candidate chunks).
# CCDP on object_packing (paper eq. 5, H = 0): ε̂ = prior + w_s·(state − prior) + Σ_failures w_z·(recovery(z_i) − prior)
# Key feature z = the final state, (x, y) where the cube came to rest (the height is left out: inside a
# basket it only says how full the basket was, and with it no demonstrated placement lay within delta_z of
# a failure into the same basket; ccdp/tasks/object_packing/__init__.py). A failure is a cube left on a
# full basket's stack, so the recovery expert learns to place elsewhere than z^f. The failure memory lasts
# the whole episode (all twelve placements, across the sub-goals).
extends: _base.yaml
method: ccdp_paper
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  recovery:
    type: mlp
    conditions: [failure]
    hidden: [256, 512, 1024]
    residual: prior     # ε_recovery = ε_prior (frozen) + Δ: the composed difference is Δ alone
    zero_init: true
    train: {steps: 3000}
    data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01,
           sampler: {type: ddpm}}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, foreach: failures, weight: 1.0}
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
quick:   # the prior and state experts as small temporal UNets, as every OP expert at quick size (dp.yaml)
  experts:
    prior: {type: unet, conditions: [], down_dims: [32, 64], kernel_size: 3, activation: silu}
    state: {type: unet, conditions: [observation], down_dims: [32, 64], kernel_size: 3, activation: silu}
    recovery: {activation: silu}
