# ccdp.yaml (the set-conditioned recovery expert) without its candidate chunks, as on door_opening and
# object_manipulation: the same experts (a reproduction that runs both trains them once). Without candidates
# the learned chunks still release between the baskets, and the failures they cause fill the memory (docs/results/history.md).
# Key feature z = the final state, (x, y) where the cube came to rest; the memory lasts the whole episode.
extends: _base.yaml
method: ccdp_set
experts:
  prior: {type: mlp, conditions: [], hidden: [256, 512, 1024]}
  state: {type: mlp, conditions: [observation], hidden: [256, 512, 1024]}
  recovery:
    type: set_mlp       # one network for the whole failure memory (ccdp/experts/set_recovery.py)
    conditions: [failure_set]
    hidden: [256, 512, 1024]
    set_hidden: 64
    residual: prior     # ε_recovery = ε_prior (frozen) + Δ
    zero_init: true
    train: {steps: 3000}
    data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
           states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01, set_size: 4, sets_per_state: 8,
           sampler: {type: ddpm}}
graph:
  base: prior
  terms:
    - {expert: state, weight: 1.0}
    - {expert: recovery, weight: {value: 0.0, after_failure: 1.0}}   # one term, once something failed
failures: {feature: final_state, delta_z: 0.3, max_failures: 8}
quick:   # every expert a small temporal UNet at quick size, as every OP expert (dp.yaml)
  experts:
    prior: {type: unet, conditions: [], down_dims: [32, 64], kernel_size: 3, activation: silu}
    state: {type: unet, conditions: [observation], down_dims: [32, 64], kernel_size: 3, activation: silu}
    recovery:   # the set encoder with a temporal UNet trunk: the MLP's releases between two baskets go (val, three
                # training seeds: +7.7 [+2.3, +13.0] points; docs/results/history.md), at 1 500 steps for the time
      type: set_unet
      conditions: [failure_set]
      down_dims: [32, 64]
      kernel_size: 3
      activation: silu
      set_hidden: 64
      residual: prior
      zero_init: true
      train: {steps: 1500}
      data: {source: recovery, feature: final_state, delta_z: 0.3, delta_x: 0.05,
             states: 100, actions_per_state: 50, w_s: 0.8, state_noise: 0.01, set_size: 4, sets_per_state: 8,
             sampler: {type: ddpm}}
